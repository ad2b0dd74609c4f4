"""The VAE's prior before and after (#15): sample quality on held-out GRASS chairs, in one run.

Trains ``cuboid-vae`` at the paper's schedule (2 x 5,000 iterations, batch 32, Adam 1e-3) on the
``train`` split of a ``shapehandles prepare grass`` folder, in three variants from the same seed:

* ``before``: the regulariser on one batch's moments (``--vae-regulariser batch``) and
  ``z ~ N(0, I)`` (``--prior-components 0``): what every earlier version did;
* ``after``: the defaults, the unbiased regulariser and the mixture prior fitted to the codes;
* ``after + cosine``: the same with ``--lr-decay cosine`` (ours, not the paper's constant rate).

Each is scored by ``shapehandles evaluate-samples``'s code (:mod:`shapehandles.eval.sample_report`)
against the held-out ``--split`` (default ``test``): MMD-CD, COV-CD, 1-NNA-CD of as many samples as
reference shapes, 1,024 surface points each. Two reference rows bound what a prior can reach:
``train shapes`` (real training chairs in place of samples) and, per variant, ``decoded training
codes`` (the decoder at the training codes themselves: no prior can do better than its decoder).
Prints the table with each variant's ratio to ``before`` and writes ``benchmarks/results/vae_prior.md``.
Finished runs are kept in ``--work`` and reused.

    .venv/bin/python benchmarks/exp_vae_prior.py --data GRASS_DIR [--work /tmp/vae_prior] [--iterations 5000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.eval import sample_metrics as sm
from shapehandles.eval.report import machine
from shapehandles.eval.sample_report import evaluate, split_sets, surface_clouds
from shapehandles.inference import load_checkpoint

RESULTS = Path(__file__).parent / "results" / "vae_prior.md"
VARIANTS = {
    "before": ["--vae-regulariser", "batch", "--prior-components", "0"],
    "after": [],
    "after + cosine": ["--lr-decay", "cosine"],
}
POINTS = 1024


def train(name: str, data: Path, work: Path, iterations: int) -> tuple[Path, float]:
    out = work / name.replace(" + ", "_")
    t0 = time.perf_counter()
    if not (out / "checkpoint.safetensors").exists():  # the CLI, as a user trains it (its thread setting included)
        subprocess.run([sys.executable, "-m", "shapehandles.cli.main", "train", "--no-progress", "--overwrite",
                        "cuboid-vae", "--data", str(data), "-o", str(out), "--iterations", str(iterations),
                        *VARIANTS[name]], check=True)
    return out, time.perf_counter() - t0


def scores(sets, refs, ref_clouds) -> dict[str, float]:
    """MMD / COV / 1-NNA of ``sets`` against the reference clouds (the report's sampler and seeds)."""
    clouds = surface_clouds(sets, POINTS, 0, 0, "sets") + ref_clouds
    d = sm.chamfer_matrix(clouds)
    s = len(sets)
    return sm.sample_scores(d[:s, :s], d[s:, s:], d[:s, s:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a 'shapehandles prepare grass' folder")
    ap.add_argument("--work", type=Path, default=Path("/tmp/vae_prior"))
    ap.add_argument("--iterations", type=int, default=5000)
    ap.add_argument("--split", default="test")
    args = ap.parse_args()
    refs = split_sets(args.data, args.split, "cuboid")
    train_sets = split_sets(args.data, "train", "cuboid")
    picked = [train_sets[i] for i in np.random.default_rng(0).choice(len(train_sets), len(refs), replace=False)]
    ref_clouds = surface_clouds(refs, POINTS, 0, 1, "references")
    rows = [("train shapes (no model)", "", scores(picked, refs, ref_clouds), None, None)]
    for name in VARIANTS:
        out, seconds = train(name, args.data, args.work, args.iterations)
        model = load_checkpoint(out, device="cpu")
        ev = evaluate(model, args.data, None, args.split, POINTS, 0)
        rec = scores(model.decode_handlesets(model.encode(picked)), refs, ref_clouds)
        rows.append((name, ev.metrics["prior"], {k: ev.metrics[k] for k in ("mmd_cd", "cov_cd", "nna_cd")}, rec,
                     (seconds, ev.metrics["spectrum"])))
        print(name, json.dumps(rows[-1][2]), "decoded training codes:", json.dumps(rec), flush=True)
    write(rows, args)


def write(rows, args) -> None:
    base = rows[1][2]
    lines = [
        "# The VAE's prior: sample quality on held-out GRASS chairs",
        "",
        f"`.venv/bin/python benchmarks/exp_vae_prior.py --data {args.data} --iterations {args.iterations}`"
        f" ({machine()}, load at the end {os.getloadavg()[0]:.1f}). `cuboid-vae`, 2 x {args.iterations} iterations,"
        f" seed 0; {len(rows) and POINTS} surface points a shape; reference: the {args.split} split. MMD-CD in units of"
        " 1e-3 (squared Chamfer, canonical frame). 1-NNA: 0.5 is ideal.",
        "",
        "| variant | prior | 1-NNA-CD | COV-CD | MMD-CD | 1-NNA ratio to before | decoded training codes: 1-NNA / COV"
        " | training s | codes: trace/Z, dims for 90% |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, prior, s, rec, extra in rows:
        rec_s = "" if rec is None else f"{rec['nna_cd']:.3f} / {rec['cov_cd']:.3f}"
        ratio = "" if extra is None else f"{s['nna_cd'] / base['nna_cd']:.2f}"
        sec, spec = ("", "") if extra is None else (
            f"{extra[0]:.0f}", f"{extra[1]['codes']['trace_per_dim']:.3f}, {extra[1]['codes']['dims_90']}")
        lines.append(f"| {name} | {prior} | {s['nna_cd']:.3f} | {s['cov_cd']:.3f} | {1e3 * s['mmd_cd']:.2f} | {ratio}"
                     f" | {rec_s} | {sec} | {spec} |")
    lines += ["", "Targets (issue #15): 1-NNA-CD <= 0.65, COV-CD >= 0.50.", ""]
    atomic.write_text(RESULTS, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
