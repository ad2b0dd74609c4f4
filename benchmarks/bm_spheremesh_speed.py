"""Sphere-mesh speed in `prepare`'s batch path, against a baseline revision in the same run.

Each PSB mesh of 5k-25k faces (the held-out size of issue #13) goes through `prepare`'s own
per-shape work, `process_item` (read the mesh, sphere-mesh it, sample its points, write the
record), in long-lived processes, one per variant:

* ``baseline``: the code of ``--baseline REV`` (a git worktree), one thread;
* ``1 thread`` and ``N threads``: this tree.

Start-up and numba compilation are excluded (every process warms up on one mesh first). The
variants take turns mesh by mesh, in a rotating order, so that a machine whose speed drifts
(a shared host) slows them alike; ratios are per mesh, then their geometric mean. Every
variant must write byte-identical records, which is checked.

    python benchmarks/bm_spheremesh_speed.py --baseline REV [--rounds 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from baseline_tree import REPO, baseline_tree

CATEGORIES = ("airplane", "chair", "fourleg", "table")

WORKER = r"""
import hashlib, json, sys, tempfile, time
from pathlib import Path
from shapehandles.data.prepare import RecordSettings, process_item
from shapehandles.data.sources import folder
items = {it.id: it for it in folder.list_items(Path(sys.argv[1]), category="mesh")}
settings = RecordSettings("folder", handles="sphere_mesh")
out = Path(tempfile.mkdtemp(prefix="bm_spheremesh_speed_"))
(out / "shapes").mkdir(); (out / "failed").mkdir()
for line in sys.stdin:
    shape_id = line.strip()
    t, c = time.perf_counter(), time.process_time()
    _, reason = process_item(items[shape_id], settings, out)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    h = hashlib.sha256()
    for p in sorted((out / "shapes").glob(shape_id + ".*")):
        h.update(p.read_bytes())
    print(json.dumps({"id": shape_id, "wall": wall, "cpu": cpu, "sha": h.hexdigest(), "failed": reason}), flush=True)
"""


def held_out_size_meshes(root: Path, lo: int, hi: int, folder: Path) -> list[str]:
    """Link the PSB meshes with ``lo..hi`` faces into ``folder``; returns their record ids."""
    ids = []
    for cat in CATEGORIES:
        for p in sorted((root / cat / "off").glob("*.off")):
            with open(p, "rb") as fh:
                fh.readline()
                faces = int(fh.readline().split()[1])
            if lo <= faces <= hi:
                (folder / f"{cat}_{p.name}").symlink_to(p)
                ids.append(f"{cat}_{p.stem}")
    return ids


class Variant:
    def __init__(self, name: str, src: Path, threads: int, meshes: Path):
        env = {**os.environ, "PYTHONPATH": str(src), "SHAPEHANDLES_THREADS": str(threads), "OMP_NUM_THREADS": "1"}
        self.name = name
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, str(meshes)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)

    def run(self, shape_id: str) -> dict:
        assert self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(shape_id + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            sys.exit(f"{self.name}: the worker process died")
        return json.loads(line)

    def close(self) -> None:
        assert self.proc.stdin
        self.proc.stdin.close()
        self.proc.wait()


def main() -> None:
    from shapehandles.data.paths import data_root
    from shapehandles.threads import available_cores

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare against (checked out in a worktree)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--min-faces", type=int, default=5000)
    ap.add_argument("--max-faces", type=int, default=25000)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks/results/spheremesh_speed.md")
    args = ap.parse_args()
    root = data_root() / "psb"
    if not root.is_dir():
        sys.exit(f"PSB meshes not found under {root} (set SHAPEHANDLES_DATA)")
    cores = available_cores()
    with tempfile.TemporaryDirectory(prefix="bm_spheremesh_speed_") as tmp, \
            baseline_tree(args.baseline, Path(tmp) / "baseline") as baseline:
        tree, meshes, rev = baseline.tree, Path(tmp) / "meshes", baseline.rev
        meshes.mkdir()
        ids = held_out_size_meshes(root, args.min_faces, args.max_faces, meshes)
        variants = [Variant(f"baseline {rev}, 1 thread", tree / "src", 1, meshes), Variant("1 thread", REPO / "src", 1, meshes)]
        if cores > 1:
            variants.append(Variant(f"{cores} threads", REPO / "src", cores, meshes))
        for v in variants:  # start-up, imports and numba's cache out of the timings
            v.run(ids[0])
        load = [os.getloadavg()[0]]
        results: dict[str, dict[str, list[dict]]] = {v.name: {i: [] for i in ids} for v in variants}
        t0 = time.time()
        for r in range(args.rounds):
            for k, shape_id in enumerate(ids):
                turn = (k + r) % len(variants)
                for v in variants[turn:] + variants[:turn]:
                    results[v.name][shape_id].append(v.run(shape_id))
                load.append(os.getloadavg()[0])
            print(f"round {r + 1}/{args.rounds} done ({time.time() - t0:.0f} s)", file=sys.stderr)
        for v in variants:
            v.close()

    base = variants[0].name
    mismatched = [i for i in ids if len({x["sha"] for v in variants for x in results[v.name][i]}) != 1]

    def best(name: str, i: str, key: str = "wall") -> float:
        return min(x[key] for x in results[name][i])

    rows = []
    for v in variants:
        walls = [best(v.name, i) for i in ids]
        cpus = [best(v.name, i, "cpu") for i in ids]
        ratio = math.exp(statistics.mean(math.log(best(base, i) / best(v.name, i)) for i in ids))
        rows.append((v.name, statistics.median(walls), statistics.mean(walls), max(walls), statistics.median(cpus), ratio))
    lines = [
        "# Sphere-meshes in `prepare`'s batch path, against a baseline in the same run",
        "",
        f"Command: `python benchmarks/bm_spheremesh_speed.py --baseline {args.baseline} --rounds {args.rounds}` "
        f"({baseline.describe()}).  ",
        f"Machine: {os.uname().machine}, {cores} cores; load average {min(load):.2f}-{max(load):.2f} while it ran.  ",
        f"Meshes: the {len(ids)} PSB meshes of {args.min_faces:,}-{args.max_faces:,} faces; per mesh `process_item` "
        "(read, sphere-mesh with the defaults, 1024 points, write the record), the best of the rounds; "
        "start-up and numba compilation excluded. Variants take turns mesh by mesh.  ",
        f"Records byte-identical across the variants: {'yes' if not mismatched else 'NO: ' + ', '.join(mismatched)}.",
        "",
        "| variant | median wall s / mesh | mean wall s | max wall s | median CPU s | speed-up vs baseline (geometric mean) |",
        "|---|---:|---:|---:|---:|---:|",
        *(f"| {n} | {med:.3f} | {mean:.3f} | {mx:.3f} | {cpu:.3f} | {ratio:.2f}x |" for n, med, mean, mx, cpu, ratio in rows),
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))
    if mismatched:
        sys.exit(1)


if __name__ == "__main__":
    main()
