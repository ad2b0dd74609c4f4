"""``scripts/link_by_up_label.py``: meshes grouped by their up-axis label, class folders kept."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "link_by_up_label.py"


def test_labelled_meshes_go_to_their_axis_and_the_rest_to_auto(tmp_path):
    root = tmp_path / "infomr"
    for cls, stem in (("Jet", "m1147"), ("Biplane", "D00199"), ("Jet", "not_labelled")):
        (root / cls).mkdir(parents=True, exist_ok=True)
        (root / cls / f"{stem}.obj").write_text("v 0 0 0\n")
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, str(SCRIPT), str(root), "Jet", "Biplane", "-o", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    found = sorted(str(p.relative_to(out)) for p in out.rglob("*.obj"))
    # labels.json: infomr/Jet/m1147 is +Y, infomr/Biplane/D00199 is -Z (relabelled in session 8)
    assert found == ["up_-z/Biplane/D00199.obj", "up_auto/Jet/not_labelled.obj", "up_y/Jet/m1147.obj"]
    assert (out / "up_y/Jet/m1147.obj").resolve() == (root / "Jet/m1147.obj").resolve()
    bad = subprocess.run([sys.executable, str(SCRIPT), str(root), "Quadruped", "-o", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and "no class folder" in bad.stderr and "Traceback" not in bad.stderr
