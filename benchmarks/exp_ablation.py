"""The paper's Table 2: the cuboid auto-encoder with L2-on-parameters vs joint training vs the full model.

GRASS chairs are prepared once (``shapehandles prepare grass``), split 90/10 by a seeded hash
of the shape id, and the three presets are trained on the 90% with the same schedule:

* ``ablation-l2``    - L2 between parameter vectors instead of the distance-field similarity;
* ``ablation-joint`` - the similarity, but both branches trained jointly on P + C;
* ``cuboid-ae``      - the full model: similarity and alternating training.

Each preset is trained under both readings of the coverage (eq. 4): ``paper`` as written and
``uncovered-cost`` (``--coverage``; docs/training.md, "Coverage readings"), six runs in all
(``--readings`` picks fewer). Each model then reconstructs the held-out 10% (encode, decode) and the reconstructions are
scored by the stand-alone evaluator against the ground-truth boxes (IoU against the union of
the GRASS boxes, Chamfer on the union's surface). The paper trains 5k iterations per stage;
on a shared 2-core CPU the default here is far shorter, and the table says so.

    .venv/bin/python benchmarks/exp_ablation.py [--iterations 1000] [--test-limit 40] [--readings paper uncovered-cost]
        [--work /tmp/shapehandles_ablation]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from shapehandles import atomic
from shapehandles.data.paths import data_root
from shapehandles.data.sources.base import unit_hash
from shapehandles.eval.evaluator import evaluate
from shapehandles.eval.report import build_report, machine, write_report
from shapehandles.handle_file import HandleSet, load_handles, save_handles
from shapehandles.loss_kinds import COVERAGES

VARIANTS = (("L2 on parameters", "ablation-l2", 0.192), ("joint training", "ablation-joint", 0.320), ("full model", "cuboid-ae", 0.352))
PAPER_ITERATIONS = 5000


def prepare_grass(work: Path, limit: int | None) -> Path:
    from shapehandles.data.prepare import RecordSettings, prepare
    from shapehandles.data.sources import get_source

    src = get_source("grass")
    items = src.list_items(src.default_root())
    out = work / "grass"
    prepare(items[:limit] if limit else items, RecordSettings(source="grass"), out, progress=True)
    return out


def split_90_10(prepared: Path, work: Path, seed: int) -> tuple[Path, list[Path]]:
    """A copy of the records whose ``meta.split`` is a seeded 90/10 train/test split; returns it and the test files."""
    out = work / "grass_9010"
    test = []
    for f in sorted((prepared / "shapes").glob("*.json")):
        hs = load_handles(f)
        sid = str(hs.meta.get("id", f.stem))
        hs.meta["split"] = "train" if unit_hash("split90", seed, sid) < 0.9 else "test"
        hs.meta["split_rule"] = f"seeded 90/10 (seed {seed})"
        dest = out / "shapes" / f.name
        save_handles(hs, dest)
        pts = f.with_name(f.name[: -len(".json")] + ".points.npy")
        link = dest.with_name(pts.name)
        if not link.exists():
            link.symlink_to(pts.resolve())
        if hs.meta["split"] == "test":
            test.append(dest)
    return out, test


def reconstruct(run_dir: Path, test: list[Path], out: Path) -> None:
    from shapehandles.inference import load_checkpoint

    model = load_checkpoint(run_dir, device="cpu")
    for i in range(0, len(test), 32):
        chunk = test[i : i + 32]
        sets = [load_handles(f) for f in chunk]
        for f, gt, rec in zip(chunk, sets, model.decode_handlesets(model.encode(sets))):
            meta = {**rec.meta, "category": gt.meta.get("category", "chair"), "id": gt.meta.get("id", f.stem)}
            save_handles(HandleSet(rec.type, rec.params, rec.existence, gt.frame, meta), out / f.name)


def _cell(summary: dict, key: str) -> str:
    """A Chamfer mean, or a dash when every prediction was empty (Chamfer undefined)."""
    return f"{summary[key]:.4f}" if key in summary else "– (no handles)"


def seconds_per_update(metrics_file: Path) -> float:
    """Training seconds per update from the run's metrics log (start-up time excluded)."""
    import json

    rows = [json.loads(line) for line in metrics_file.read_text().splitlines() if line.strip()]
    first, last = rows[0], rows[-1]
    return (last["time_s"] - first["time_s"]) / max(last["step"] - first["step"], 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=1000, help="per stage (the paper: 5000)")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--limit", type=int, default=None, help="only the first N GRASS chairs (default: all 2214)")
    ap.add_argument("--test-limit", type=int, default=40, help="score only the first N held-out chairs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--readings", nargs="+", choices=COVERAGES, default=list(COVERAGES),
                    help="coverage readings to train every preset with (default: both)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/shapehandles_ablation"))
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "ablation.md")
    args = ap.parse_args()
    if not (data_root() / "grass_chairs").exists():
        sys.exit(f"exp_ablation: GRASS chairs not found under {data_root()} (set SHAPEHANDLES_DATA)")
    import torch

    from shapehandles.train import preset, run

    torch.set_num_threads(1)  # small batches on a shared 2-core machine: threads only add contention

    t0 = time.perf_counter()
    data, test = split_90_10(prepare_grass(args.work, args.limit), args.work, args.seed)
    n_train = sum(1 for f in (data / "shapes").glob("*.json")) - len(test)
    scored = test[: args.test_limit]
    gt_dir = args.work / "gt_test"
    for f in scored:
        save_handles(load_handles(f), gt_dir / f.name)
    rows = []
    for label, name, paper in VARIANTS:
        for reading in args.readings:
            tag = name if reading == "paper" else f"{name}-{reading}"
            cfg = preset(name, data=data, out=args.work / "runs" / tag, iterations=args.iterations, coverage=reading,
                         batch_size=args.batch_size, seed=args.seed, device="cpu",
                         checkpoint_every=max(args.iterations, 1))
            t = time.perf_counter()
            run_dir = run(cfg, progress=True)
            train_s = time.perf_counter() - t
            pred_dir = args.work / "pred" / tag
            reconstruct(run_dir, scored, pred_dir)
            shape_rows, _ = evaluate(pred_dir, gt_dir)
            rep = build_report(shape_rows, str(pred_dir), str(gt_dir), [])
            write_report(rep, args.work / f"{tag}_report.json")
            rows.append((label, name, reading, paper, rep["categories"]["all"], train_s, cfg))
            print(f"{label} ({reading}): IoU {rep['categories']['all']['iou']:.3f} (train {train_s:.0f} s)", file=sys.stderr)
    total = time.perf_counter() - t0
    cmd = " ".join(["python", "benchmarks/exp_ablation.py", *sys.argv[1:]])
    lines = [
        "# Ablation (the paper's Table 2): cuboid auto-encoder on GRASS chairs",
        "",
        f"Command: `.venv/bin/{cmd}` ({total / 60:.1f} min in all on {machine()}, shared with other jobs;",
        f"load average {os.getloadavg()[0]:.1f} at the end; torch {torch.__version__}, CPU).",
        f"Data: {n_train} GRASS chairs for training, {len(test)} held out (seeded 90/10 split by shape id, seed {args.seed});",
        f"the first {len(scored)} held-out chairs are scored. Ground truth: the union of the GRASS boxes (filtered of",
        "degenerate boxes; at most 30 largest kept, as in training).",
        ("**Stopped early**: " if args.iterations < PAPER_ITERATIONS else "The paper's schedule: ")
        + f"{args.iterations} iterations per stage, batch {args.batch_size} (the paper: {PAPER_ITERATIONS} per",
        "stage); every variant gets the same number of updates (the joint run trains 2x iterations in one stage).",
        "Protocol shapehandles v1 (docs/protocol.md): IoU on 100k seeded points in [-1.05, 1.05]^3; Chamfer on 100k",
        "samples of each union's surface (canonical frame, radius 1; CD-L2 squared).",
        "Coverage: `paper` is eq. 4 as written; `uncovered-cost` adds, per target, the chance that no handle exists",
        "times the target's largest D (docs/training.md, \"Coverage readings\"). The paper reports one number per variant.",
        "",
        "| variant | preset | coverage | IoU | voxel IoU 32³ | CD-L1 | CD-L2 | F@0.02 | handles | train min "
        "| paper IoU (as reported) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, name, reading, paper, s, train_s, cfg in rows:
        lines.append(
            f"| {label} | `{name}` | `{reading}` | {s['iou']:.3f} | {s['voxel_iou']:.3f} | {_cell(s, 'chamfer_l1')} | "
            f"{_cell(s, 'chamfer_l2')} | {s['fscore']:.3f} | {s['handles']:.1f} | {train_s / 60:.1f} | {paper:.3f} |"
        )
    per_update = seconds_per_update(rows[-1][-1].out / "metrics.jsonl")
    lines += [
        "",
        f"The full schedule ({PAPER_ITERATIONS} iterations per stage, 2 stages) would take about "
        f"{per_update * 2 * PAPER_ITERATIONS / 60:.0f} min per variant at this run's speed ({per_update:.2f} s per update).",
    ]
    atomic.write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
