"""`shapehandles parse` with each shipped model, cold (start-up included), against a baseline revision.

Issue #17's budget: one mesh parsed with a shipped model in at most 2 s wall on this CPU,
start-up included (5 s with ``--refine``). Each row is a real mesh of the kind the model was
trained on, parsed as a user would (``--up auto``); each run is a fresh process, as from a shell.
The baseline (``--baseline REV``, a git worktree) and this tree take turns row by row, in a
rotating order, so that a machine whose speed drifts slows them alike; the handle files of the
two must be equal (apart from the checkpoint's path, and float32 rounding: :data:`TOLERANCE`), which is
checked. ``--refine`` runs of this tree follow. ``import torch`` alone is timed too: what a plain
parse no longer pays (the network runs in numpy). With ``--refine`` the variants are compared on
``parse --refine`` instead (results in ``parse_time_refine.md``).

    python benchmarks/bm_parse_time.py --baseline REV [--rounds 3] [--refine] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from baseline_tree import REPO, baseline_tree

# (mesh under the data root, --category, --handles): one per shipped model
ROWS = (
    ("coseg_chairs/meshes/0002.obj", "chair", "cuboid"),
    ("coseg_chairs/meshes/0002.obj", "chair", "sphere_mesh"),
    ("psb/airplane/off/69.off", "airplane", "sphere_mesh"),
    ("psb/table/off/145.off", "table", "cuboid"),
    ("infomr/RectangleTable/D00187.obj", "table", "sphere_mesh"),
    ("tosca/cat0.off", "animal", "sphere_mesh"),
)
TOLERANCE = 1e-5


def timed(cmd: list[str], src: Path) -> float:
    """Wall seconds of one fresh process running ``cmd`` with ``src`` on the path."""
    env = {**os.environ, "PYTHONPATH": str(src), "PYTHONWARNINGS": "ignore"}
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    return wall


def parse_cmd(mesh: Path, category: str, handles: str, out: Path, refine: bool = False) -> list[str]:
    return [sys.executable, "-m", "shapehandles.cli.main", "parse", str(mesh), "--category", category,
            "--handles", handles, "--up", "auto", "-o", str(out)] + (["--refine"] if refine else [])


def difference(a: Path, b: Path) -> float:
    """The largest difference of two handle files' parameters and existence (inf when anything else
    differs but the checkpoint path, which names the tree that wrote it): numpy and torch forward
    passes round float32 differently, by about 1e-6."""
    da, db = (json.loads(p.read_text()) for p in (a, b))
    for d in (da, db):
        d.get("meta", {}).pop("checkpoint", None)
    arrays = [(np.asarray(da.pop(k), float), np.asarray(db.pop(k), float)) for k in ("params", "existence")]
    if da != db or any(x.shape != y.shape for x, y in arrays):
        return float("inf")
    return max(float(np.abs(x - y).max(initial=0.0)) for x, y in arrays)


def main() -> None:
    from shapehandles import atomic
    from shapehandles.data.paths import data_root

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare against (checked out in a worktree)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--refine", action="store_true", help="compare the variants on parse --refine")
    ap.add_argument("--out", type=Path, default=None, help="default: benchmarks/results/parse_time[_refine].md")
    args = ap.parse_args()
    out = args.out or REPO / f"benchmarks/results/parse_time{'_refine' if args.refine else ''}.md"
    flag = " --refine" if args.refine else ""
    root = data_root()
    missing = [r[0] for r in ROWS if not (root / r[0]).is_file()]
    if missing:
        sys.exit(f"meshes not found under {root} (set SHAPEHANDLES_DATA): {', '.join(missing)}")
    refined, torch_import, load = {}, [], [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="bm_parse_time_") as tmp, baseline_tree(args.baseline, Path(tmp) / "baseline") as baseline:
        variants = (f"baseline {baseline.rev}", "this tree")
        walls = {(v, r): [] for v in variants for r in range(len(ROWS))}
        srcs = {variants[0]: baseline.tree / "src", variants[1]: REPO / "src"}
        outs = {v: Path(tmp) / f"{k}.json" for k, v in enumerate(variants)}
        timed(parse_cmd(root / ROWS[0][0], *ROWS[0][1:], outs[variants[1]]), srcs[variants[1]])  # warm the file cache
        mismatched, worst = set(), 0.0
        for rnd in range(args.rounds):
            for r, (mesh, cat, handles) in enumerate(ROWS):
                order = variants if (r + rnd) % 2 == 0 else variants[::-1]
                for v in order:
                    walls[v, r].append(timed(parse_cmd(root / mesh, cat, handles, outs[v], args.refine), srcs[v]))
                worst = max(worst, difference(outs[variants[0]], outs[variants[1]]))
                if worst > TOLERANCE:
                    mismatched.add(r)
                torch_import.append(timed([sys.executable, "-c", "import torch"], srcs[variants[1]]))
                load.append(os.getloadavg()[0])
            print(f"round {rnd + 1}/{args.rounds} done", file=sys.stderr)
        for r, (mesh, cat, handles) in enumerate(ROWS if not args.refine else ()):
            refined[r] = min(timed(parse_cmd(root / mesh, cat, handles, Path(tmp) / "r.json", refine=True), srcs[variants[1]])
                             for _ in range(max(1, args.rounds - 1)))

    def med(v: str, r: int) -> float:
        return statistics.median(walls[v, r])

    extra = not args.refine  # the plain comparison adds this tree's --refine column
    lines = [
        f"# `shapehandles parse{flag}` with each shipped model, cold, against a baseline in the same run",
        "",
        f"Command: `python benchmarks/bm_parse_time.py --baseline {args.baseline} --rounds {args.rounds}{flag}` "
        f"({baseline.describe()}).  ",
        f"Machine: {os.uname().machine}, {len(os.sched_getaffinity(0))} cores; load average {min(load):.2f}-{max(load):.2f} "
        f"while it ran. `import torch` alone: median {statistics.median(torch_import):.2f} s "
        f"({min(torch_import):.2f}-{max(torch_import):.2f}).  ",
        "Each cell: the median wall time of fresh `shapehandles parse MESH --category C --handles H --up auto -o OUT.json"
        f"{flag}` processes ({args.rounds} rounds, the variants in turn)"
        + (f"; `--refine`: this tree, the best of {max(1, args.rounds - 1)}" if extra else "")
        + ". The issue's budget: 2 s, 5 s with `--refine`.  ",
        f"Handle files equal across the variants (parameters and existence within {TOLERANCE:g}): "
        f"{'yes' if not mismatched else 'NO: ' + ', '.join(ROWS[r][0] for r in sorted(mismatched))}; largest difference {worst:.1e}.",
        "",
        f"| mesh | model | {variants[0]} | this tree | ratio |" + (" this tree, `--refine` |" if extra else ""),
        "|---|---|---:|---:|---:|" + ("---:|" if extra else ""),
        *(f"| `{mesh}` | {cat}-{handles.replace('_', '')} | {med(variants[0], r):.2f} s | {med(variants[1], r):.2f} s | "
          f"{med(variants[0], r) / med(variants[1], r):.2f}x |" + (f" {refined[r]:.2f} s |" if extra else "")
          for r, (mesh, cat, handles) in enumerate(ROWS)),
        "",
    ]
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out, "\n".join(lines))
    print("\n".join(lines))
    if mismatched:
        sys.exit(1)


if __name__ == "__main__":
    main()
