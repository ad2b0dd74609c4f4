"""``prepare --split-parts R``: how well the PCA cuboids of COSEG's chairs fit when coarse parts are split.

COSEG labels four legs and their stretchers as one part, whose one box is mostly empty. For each
``R`` (0 is one box per part, the paper's), every chair of the chosen seeded splits is prepared as
``shapehandles prepare coseg --split-parts R`` does (:func:`shapehandles.data.prepare.make_record`)
and its boxes are scored against the mesh (protocol v1 IoU, :func:`shapehandles.eval.evaluate_pair`).
``R`` is chosen on ``val``; ``test`` checks it. Writes a markdown table (mean IoU, boxes per chair,
seconds per chair to fit the boxes).

    .venv/bin/python benchmarks/bm_split_parts.py [--ratios 0 0.5 0.6 0.7 0.8] [--splits val test] [--out benchmarks/results/split_parts.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.data.paths import data_root
from shapehandles.data.prepare import RecordSettings, make_record, shape_split
from shapehandles.data.sources import coseg
from shapehandles.eval.evaluator import evaluate_pair
from shapehandles.eval.report import machine
from shapehandles.eval.shapes import load_shape

OUT = Path(__file__).parent / "results" / "split_parts.md"


def score(items, ratio: float) -> dict[str, float]:
    """Mean IoU, mean / max boxes and seconds per chair of the ``--split-parts ratio`` supervision."""
    ious, boxes, seconds = [], [], []
    for it in items:
        t0 = time.perf_counter()
        record, _ = make_record(it, RecordSettings("coseg", points=16, split_parts=ratio))
        seconds.append(time.perf_counter() - t0)
        ious.append(evaluate_pair(record, load_shape(it.path), surface=False)["iou"])
        boxes.append(len(record.params))
    return {"iou": float(np.mean(ious)), "boxes": float(np.mean(boxes)), "max": int(max(boxes)),
            "seconds": float(np.mean(seconds))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ratios", type=float, nargs="+", default=[0.0, 0.5, 0.6, 0.7, 0.8])
    ap.add_argument("--splits", nargs="+", default=["val", "test"], choices=["train", "val", "test"])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    root = data_root() / "coseg_chairs"
    if not (root / "seg").is_dir():
        sys.exit(f"COSEG chairs not found at {root} (set SHAPEHANDLES_DATA)")
    items = coseg.list_items(root)
    by_split = {s: [it for it in items if shape_split(it, 0)[0] == s] for s in args.splits}
    head = " | ".join(f"{s} IoU ({len(by_split[s])}) | boxes mean / max" for s in args.splits)
    lines = [f"| `--split-parts` | {head} | s / chair |", "|---" * (2 * len(args.splits) + 2) + "|"]
    t0 = time.time()
    for ratio in args.ratios:
        rows = {s: score(by_split[s], ratio) for s in args.splits}
        cells = " | ".join(f"{r['iou']:.3f} | {r['boxes']:.1f} / {r['max']}" for r in rows.values())
        secs = np.mean([r["seconds"] for r in rows.values()])
        lines.append(f"| {ratio:g} | {cells} | {secs:.2f} |")
        print(lines[-1], flush=True)
    text = "\n".join([
        "# COSEG chairs: PCA cuboids with `--split-parts`", "",
        f"`.venv/bin/python benchmarks/bm_split_parts.py {' '.join(sys.argv[1:])}`".replace(" `", "`"),
        f"({time.time() - t0:.0f} s on {machine()}, load {os.getloadavg()[0]:.1f} at the end). Protocol v1 IoU of",
        "the supervision against the meshes, seeded 80/10/10 split (seed 0); s / chair is the time to load",
        "a chair and fit its boxes.", "", *lines, ""])
    atomic.write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
