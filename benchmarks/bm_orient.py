"""The shipped up-axis estimator on the held-out real meshes, each under all 24 axis rotations.

For every mesh of the held-out split (:func:`shapehandles.orient.dataset.split`, never trained on)
and every proper axis-aligned rotation ``G``, the estimator sees ``G`` applied to the mesh's
canonical surface points (a different 2048-point subset per rotation) and is right when its up
vector is ``G e_y``. Writes a per-category and per-source table.

    .venv/bin/python benchmarks/bm_orient.py [--cache /tmp/orient_points] [--out benchmarks/results/orient.md]
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.data.paths import data_root
from shapehandles.eval.report import machine
from shapehandles.orient.dataset import canonical_points, labelled_meshes, split
from shapehandles.orient.estimator import WEIGHTS, estimate_up
from shapehandles.orient.rotations import axis_rotations

POOL_POINTS = 4096


def score(meshes, cache: Path, weights: Path = WEIGHTS) -> dict[str, list[float]]:
    """Per mesh key, the share of the 24 rotations whose up axis is recovered."""
    g = axis_rotations()
    out = {}
    for m in meshes:
        p = canonical_points(m, POOL_POINTS, cache).astype(np.float64)
        hits = [float(np.allclose(estimate_up(p @ r.T, seed=k, weights=weights).up_vector, r[:, 1])) for k, r in enumerate(g)]
        out[m.key] = float(np.mean(hits))
    return out


def display(path: Path) -> str:
    """A weights path relative to the repository when it lies inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def table(meshes, hits: dict[str, float], by) -> list[str]:
    rows = defaultdict(list)
    for m in meshes:
        rows[by(m)].append(hits[m.key])
    lines = ["| | meshes | up recovered (of 24 rotations each) | meshes right under all 24 |", "|---|---|---|---|"]
    for name in sorted(rows):
        r = np.array(rows[name])
        lines.append(f"| {name} | {len(r)} | {100 * r.mean():.1f}% | {int((r == 1).sum())} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/orient_points"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/orient.md"))
    ap.add_argument("--weights", type=Path, default=WEIGHTS, help="an estimator other than the shipped one")
    args = ap.parse_args()
    load = Path("/proc/loadavg").read_text().split()[:3] if os.path.exists("/proc/loadavg") else ["?"]
    _, test = split(labelled_meshes(data_root()))
    t = time.time()
    hits = score(test, args.cache, args.weights)
    seconds = time.time() - t
    wrong = sorted((h, k) for k, h in hits.items() if h < 1)
    text = "\n".join([
        "# Up-axis estimator on held-out real meshes, under the 24 axis rotations", "",
        f"`.venv/bin/python benchmarks/bm_orient.py` (weights: `{display(args.weights)}`; "
        f"{len(test)} held-out meshes x 24 rotations in {seconds:.0f} s on {machine()}, load average {' '.join(load)} at the start).", "",
        "## By category", "", *table(test, hits, lambda m: m.category), "",
        "## By source folder", "", *table(test, hits, lambda m: m.folder), "",
        "## Meshes not right under every rotation", "",
        *([f"- `{k}`: {100 * h:.0f}%" for h, k in wrong] or ["- none"]), "",
    ])
    atomic.write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
