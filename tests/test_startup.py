"""Start-up: ``info``, ``export``, ``orient``, a plain ``parse``, ``--help`` and every ``COMMAND --help``
never import torch (issues #13, #17); ``parse --refine`` imports torch but neither trimesh nor numba.

Each command runs in a fresh interpreter, which then reports whether ``torch`` was imported: the
hard test. Wall times depend on the machine's load, so they are only printed (``pytest -s``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from shapehandles.cli.main import available_commands
from shapehandles.handle_file import Frame, HandleSet, save_handles

# Runs the CLI in-process, then prints which of the slow imports it made (the last line of stdout).
_PROBE = """
import json, sys
from shapehandles.cli.main import main
try:
    main(sys.argv[1:])
    code = 0
except SystemExit as e:
    code = e.code or 0
print(json.dumps({"code": code, "imported": [m for m in ("numba", "torch", "trimesh") if m in sys.modules]}))
"""


def _probe(*args: str) -> tuple[dict, float]:
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, *map(str, args)], capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    wall = time.perf_counter() - start
    assert proc.stdout.strip(), proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), wall


def _sets(tmp_path):
    """One small handle file of every type, with a frame (what parse writes)."""
    rng = np.random.default_rng(0)
    c = rng.uniform(-0.5, 0.5, (8, 3))
    box = np.concatenate([c, rng.uniform(0.05, 0.3, (8, 3)), rng.normal(size=(8, 6))], 1)
    tri = np.concatenate([rng.uniform(0.02, 0.15, (8, 3)), (c[:, None] + rng.normal(0, 0.15, (8, 3, 3))).reshape(8, 9)], 1)
    sq = np.concatenate([box, rng.uniform(0.2, 2.0, (8, 2))], 1)
    out = {}
    for kind, params in (("cuboid", box), ("sphere_triangle", tri), ("superquadric", sq)):
        out[kind] = save_handles(HandleSet(kind, params, frame=Frame(np.ones(3), 2.0)), tmp_path / f"{kind}.json")
    return out


def _commands():
    argvs = [["--help"], ["train", "cuboid-parse", "--help"]]
    return argvs + [[name, "--help"] for name in available_commands()]


@pytest.mark.parametrize("argv", _commands(), ids=" ".join)
def test_help_does_not_import_torch(argv):
    result, wall = _probe(*argv)
    print(f"{' '.join(argv)}: {wall:.2f} s")
    assert result["code"] == 0 and "torch" not in result["imported"]


@pytest.mark.parametrize("kind", ["cuboid", "sphere_triangle", "superquadric"])
def test_info_and_export_do_not_import_torch(tmp_path, kind):
    path = _sets(tmp_path)[kind]
    for argv in (["info", path], ["info", path, "--json-output"], ["export", path, "-o", tmp_path / "x.glb"]):
        result, wall = _probe(*argv)
        print(f"{argv[0]} {kind}: {wall:.2f} s")
        assert result["code"] == 0 and "torch" not in result["imported"], argv
    assert (tmp_path / "x.glb").stat().st_size > 0


@pytest.mark.parametrize("handles", ["cuboid", "sphere_mesh"])
def test_a_plain_parse_and_orient_do_not_import_torch(tmp_path, handles):
    """The parser and the up-axis estimator run in numpy, so ``parse --up auto`` (a shipped model)
    and ``orient`` skip torch's start-up, most of a parse's wall time."""
    from shapehandles.data.procedural import generate

    s = generate("chair", 2)
    mesh = tmp_path / "chair.obj"
    z_up = s.vertices @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T  # +Y -> +Z, a proper rotation
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in z_up) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in s.faces))
    for argv in (["parse", mesh, "-o", tmp_path / "c.json", "--category", "chair", "--handles", handles, "--up", "auto"],
                 ["orient", mesh]):
        result, wall = _probe(*argv)
        print(f"{argv[0]} {handles}: {wall:.2f} s")
        assert result["code"] == 0 and "torch" not in result["imported"], argv
    assert json.loads((tmp_path / "c.json").read_text())["meta"]["model"] == f"chair-{handles.replace('_', '')}"


def test_a_refined_sphere_mesh_parse_skips_trimesh_and_numba(tmp_path):
    """``parse --refine`` needs torch, but not trimesh (the icosphere of the sphere-triangles'
    meshes is in-house) nor numba (the set losses): 0.8 s of its 5 s budget on this CPU."""
    from shapehandles.data.procedural import generate

    s = generate("chair", 3)
    mesh = tmp_path / "chair.obj"
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in s.vertices) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in s.faces))
    out = tmp_path / "c.json"
    result, wall = _probe("parse", mesh, "-o", out, "--category", "chair", "--handles", "sphere_mesh", "--refine")
    print(f"parse --refine sphere_mesh: {wall:.2f} s")
    assert result == {"code": 0, "imported": ["torch"]}
    assert "refine" in json.loads(out.read_text())["meta"]
