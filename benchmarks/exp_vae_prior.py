"""The VAE's prior before and after (#15): sample quality on held-out GRASS chairs, in one run.

Trains ``cuboid-vae`` at the paper's schedule (2 x 5,000 iterations, batch 32, Adam 1e-3; the wide
variants longer) on the ``train`` split of a ``shapehandles prepare grass`` folder, in these variants
from the same seed:

* ``before``: the regulariser on one batch's moments (``--vae-regulariser batch``) and
  ``z ~ N(0, I)`` (``--prior-components 0``): what every earlier version did;
* ``after, 10 components``: the unbiased regulariser and a 10-component mixture prior fitted to
  the codes, stored with full covariances: the defaults of the versions before the low-rank prior;
* ``after``: the defaults, the same regulariser and a prior of up to 256 components (at least 6
  training codes each) stored at rank 16 (chosen on the val split, docs/generation.md);
* ``after + cosine``: the defaults with ``--lr-decay cosine`` (ours, not the paper's constant rate);
* ``wide, 2 x longer, 64 components``: ``after + cosine`` with a 1,024-wide decoder (``--hidden
  1024``; the paper's is 256), twice the iterations and a 64-component full-covariance prior;
* ``wide, 4 x longer, 256 components``: the same at four times the iterations with 256 full
  components (about 7 training codes a component): what the decoder and the prior can reach
  together (ours; chosen on the val split).

Each is scored by ``shapehandles evaluate-samples``'s code (:mod:`shapehandles.eval.sample_report`)
against the held-out ``--split`` (default ``test``): MMD-CD, COV-CD, 1-NNA-CD of as many samples as
reference shapes, 1,024 surface points each. Two reference rows bound what a prior can reach:
``train shapes`` (real training chairs in place of samples) and, per variant, ``decoded training
codes`` (the decoder at the training codes themselves: no prior can do better than its decoder).
A copy check guards the many-component prior: the median Chamfer distance from each sample, and
from each reference shape, to its nearest of 400 seeded training shapes (samples that copied their
training shapes would sit nearer than the held-out shapes do). Prints the table with each variant's
ratio to ``before`` and writes ``benchmarks/results/vae_prior.md``. Finished runs are kept in
``--work`` and reused; the training seconds are those of their metrics logs.

    .venv/bin/python benchmarks/exp_vae_prior.py --data GRASS_DIR [--work /tmp/vae_prior] [--iterations 5000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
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
    "after, 10 components": ["--prior-components", "10", "--prior-rank", "0"],
    "after": [],
    "after + cosine": ["--lr-decay", "cosine"],
    "wide, 2 x longer, 64 components": ["--lr-decay", "cosine", "--hidden", "1024", "--prior-components", "64",
                                        "--prior-rank", "0"],
    "wide, 4 x longer, 256 components": ["--lr-decay", "cosine", "--hidden", "1024", "--prior-components", "256",
                                         "--prior-rank", "0"],
}
LONGER = {"wide, 2 x longer, 64 components": 2, "wide, 4 x longer, 256 components": 4}  # x --iterations
COPY_CHECK = 400
POINTS = 1024


def train(name: str, data: Path, work: Path, iterations: int) -> tuple[Path, float]:
    """The variant's run folder (trained unless finished there) and its training seconds."""
    out = work / name.replace(" + ", "_").replace(", ", "_").replace(" ", "_")
    if not (out / "checkpoint.safetensors").exists():  # the CLI, as a user trains it (its thread setting included)
        subprocess.run([sys.executable, "-m", "shapehandles.cli.main", "train", "--no-progress", "--overwrite",
                        "cuboid-vae", "--data", str(data), "-o", str(out),
                        "--iterations", str(iterations * LONGER.get(name, 1)), *VARIANTS[name]], check=True)
    return out, json.loads((out / "metrics.jsonl").read_text().splitlines()[-1])["time_s"]


def scores(sets, refs, ref_clouds, seed: int = 0) -> dict[str, float]:
    """MMD / COV / 1-NNA of ``sets`` against the reference clouds (the report's sampler and seeds)."""
    clouds = surface_clouds(sets, POINTS, seed, 0, "sets") + ref_clouds
    d = sm.chamfer_matrix(clouds)
    s = len(sets)
    return sm.sample_scores(d[:s, :s], d[s:, s:], d[:s, s:])


def copy_check_clouds(train_sets) -> list:
    """Surface clouds of the copy check's seeded training shapes (at most ``COPY_CHECK``)."""
    pool = np.random.default_rng(2).choice(len(train_sets), min(COPY_CHECK, len(train_sets)), replace=False)
    return surface_clouds([train_sets[i] for i in pool], POINTS, 0, 2, "training shapes")


def near_train(clouds, train_clouds) -> float:
    """The copy check: the median Chamfer distance from each cloud to its nearest training cloud."""
    return float(np.median(sm.chamfer_matrix(clouds, train_clouds).min(1)))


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
    train_clouds = copy_check_clouds(train_sets)
    ref_near = near_train(ref_clouds, train_clouds)
    rows = [("train shapes (no model)", "", scores(picked, refs, ref_clouds), None, None)]
    for name in VARIANTS:
        out, seconds = train(name, args.data, args.work, args.iterations)
        model = load_checkpoint(out, device="cpu")
        ev = evaluate(model, args.data, None, args.split, POINTS, 0)
        rec = scores(model.decode_handlesets(model.encode(picked)), refs, ref_clouds)
        near = near_train(surface_clouds(ev.samples, POINTS, 0, 0, "samples"), train_clouds)
        rows.append((name, ev.metrics["prior"], {k: ev.metrics[k] for k in ("mmd_cd", "cov_cd", "nna_cd")}, rec,
                     (seconds, ev.metrics["spectrum"], near)))
        print(name, json.dumps(rows[-1][2]), "decoded training codes:", json.dumps(rec), flush=True)
    write(rows, args, ref_near)


def write(rows, args, ref_near: float) -> None:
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
        " | training s | codes: trace/Z, dims for 90% | samples' median CD to the nearest training shape (1e-3) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, prior, s, rec, extra in rows:
        rec_s = "" if rec is None else f"{rec['nna_cd']:.3f} / {rec['cov_cd']:.3f}"
        ratio = "" if extra is None else f"{s['nna_cd'] / base['nna_cd']:.2f}"
        sec, spec, near = ("", "", "") if extra is None else (
            f"{extra[0]:.0f}", f"{extra[1]['codes']['trace_per_dim']:.3f}, {extra[1]['codes']['dims_90']}",
            f"{1e3 * extra[2]:.2f}")
        lines.append(f"| {name} | {prior} | {s['nna_cd']:.3f} | {s['cov_cd']:.3f} | {1e3 * s['mmd_cd']:.2f} | {ratio}"
                     f" | {rec_s} | {sec} | {spec} | {near} |")
    lines += ["", f"Copy check: the held-out shapes' own median CD to their nearest of {COPY_CHECK} seeded training shapes is"
              f" {1e3 * ref_near:.2f}e-3; samples well below it would be copies of training shapes.",
              "", "Targets (issue #15): 1-NNA-CD <= 0.65, COV-CD >= 0.50.", ""]
    atomic.write_text(RESULTS, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
