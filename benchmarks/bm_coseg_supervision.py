"""How well COSEG's chairs are fitted by their supervision under ``prepare``'s knobs.

- ``--split-parts R`` (cuboids): COSEG labels four legs and their stretchers as one part, whose
  one box is mostly empty; ``R`` > 0 splits such parts (0 is one box per part, the paper's).
- ``--hausdorff H`` (sphere-meshes): the adaptive rule's bound (the paper's 0.2); a tighter one
  gives finer sphere-meshes.

For each value, every chair of the chosen seeded splits is prepared as ``shapehandles prepare
coseg`` does (:func:`shapehandles.data.prepare.make_record`) and its handles are scored against the
mesh (protocol v1 IoU, :func:`shapehandles.eval.evaluate_pair`). Values are chosen on ``val``;
``test`` checks them. Writes one markdown section per sweep (mean IoU, handles per chair, seconds per
chair to load it and compute its handles); a rerun of a sweep replaces its section.

    .venv/bin/python benchmarks/bm_coseg_supervision.py [--split-parts 0 0.5 0.6 0.7 0.8] [--hausdorff 0.2 0.1 0.05] [--splits val test]
"""

from __future__ import annotations

import argparse
import os
import re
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

OUT = Path(__file__).parent / "results" / "coseg_supervision.md"
SWEEPS = {  # flag -> (handles, RecordSettings field, section title)
    "--split-parts": ("cuboid", "split_parts", "PCA cuboids with `--split-parts`"),
    "--hausdorff": ("sphere_mesh", "hausdorff", "sphere-meshes with `--hausdorff`"),
}


def score(items, handles: str, field: str, value: float) -> dict[str, float]:
    """Mean IoU, mean / max handles and seconds per chair of the supervision with ``field = value``."""
    ious, boxes, seconds = [], [], []
    for it in items:
        t0 = time.perf_counter()
        record, _ = make_record(it, RecordSettings("coseg", handles=handles, points=16, **{field: value}))
        seconds.append(time.perf_counter() - t0)
        ious.append(evaluate_pair(record, load_shape(it.path), surface=False)["iou"])
        boxes.append(len(record.params))
    return {"iou": float(np.mean(ious)), "boxes": float(np.mean(boxes)), "max": int(max(boxes)),
            "seconds": float(np.mean(seconds))}


def sweep(flag: str, values: list[float], by_split: dict[str, list]) -> str:
    """One markdown section: a row per value of ``flag``."""
    handles, field, title = SWEEPS[flag]
    head = " | ".join(f"{s} IoU ({len(v)}) | handles mean / max" for s, v in by_split.items())
    lines = [f"| `{flag}` | {head} | s / chair |", "|---" * (2 * len(by_split) + 2) + "|"]
    t0 = time.time()
    for value in values:
        rows = {s: score(v, handles, field, value) for s, v in by_split.items()}
        cells = " | ".join(f"{r['iou']:.3f} | {r['boxes']:.1f} / {r['max']}" for r in rows.values())
        lines.append(f"| {value:g} | {cells} | {np.mean([r['seconds'] for r in rows.values()]):.2f} |")
        print(lines[-1], flush=True)
    command = f"{flag} {' '.join(f'{v:g}' for v in values)} --splits {' '.join(by_split)}"
    return "\n".join([
        f"## COSEG chairs: {title}", "",
        f"`.venv/bin/python benchmarks/bm_coseg_supervision.py {command}`",
        f"({time.time() - t0:.0f} s on {machine()}, load {os.getloadavg()[0]:.1f} at the end). Protocol v1 IoU of",
        "the supervision against the meshes, seeded 80/10/10 split (seed 0); s / chair is the time to load",
        "a chair and compute its handles.", "", *lines, ""])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split-parts", type=float, nargs="+", default=[])
    ap.add_argument("--hausdorff", type=float, nargs="+", default=[])
    ap.add_argument("--splits", nargs="+", default=["val", "test"], choices=["train", "val", "test"])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    if not (args.split_parts or args.hausdorff):
        ap.error("give --split-parts and / or --hausdorff values to sweep")
    root = data_root() / "coseg_chairs"
    if not (root / "seg").is_dir():
        sys.exit(f"COSEG chairs not found at {root} (set SHAPEHANDLES_DATA)")
    items = coseg.list_items(root)
    by_split = {s: [it for it in items if shape_split(it, 0)[0] == s] for s in args.splits}
    text = args.out.read_text(encoding="utf-8") if args.out.is_file() else "# COSEG chairs: the supervision's fit\n"
    for flag, values in (("--split-parts", args.split_parts), ("--hausdorff", args.hausdorff)):
        if values:
            section = sweep(flag, values, by_split)
            title = section.splitlines()[0]
            old = re.compile(rf"^{re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
            text = old.sub(section + "\n", text) if old.search(text) else text.rstrip("\n") + "\n\n" + section
    atomic.write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
