"""One cuboid VAE per PartNet category from the ShapeAssembly programs (#15): samples and metrics.

For each of chair, table, storage: ``shapehandles prepare shapeassembly --categories CAT`` (the
programs executed into their leaf cuboids, PartNet's official train / val split), ``shapehandles
train cuboid-vae`` at the paper's schedule (2 x 5,000 iterations, the default prior) on ``train``,
then ``shapehandles evaluate-samples`` on the held-out ``val`` split (as many samples as val
shapes). Every step is the command line's, run as a subprocess; finished steps in ``--work`` are
reused. Writes ``benchmarks/results/shapeassembly_vaes.md`` and copies each report's
``samples.png`` to ``docs/figures/shapeassembly_samples_<cat>.png``.

    .venv/bin/python benchmarks/exp_shapeassembly_vaes.py [--root ../shared/data/shapeassembly_partnet] [--work /tmp/sa_vaes]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from shapehandles import atomic
from shapehandles.data.paths import data_root
from shapehandles.eval.report import machine

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "shapeassembly_vaes.md"
CATEGORIES = ("chair", "table", "storage")


def cli(*args: str) -> str:
    return subprocess.run([sys.executable, "-m", "shapehandles.cli.main", *args], check=True, capture_output=True,
                          text=True).stdout


def one(cat: str, root: Path, work: Path, iterations: int) -> dict:
    data, run, report = work / f"sa_{cat}", work / f"sa_vae_{cat}", work / f"sa_eval_{cat}"
    cli("prepare", "shapeassembly", "--root", str(root), "--categories", cat, "-o", str(data), "--quiet")
    if not (run / "checkpoint.safetensors").exists():
        cli("train", "--no-progress", "cuboid-vae", "--data", str(data), "-o", str(run), "--iterations", str(iterations))
    if not (report / "metrics.json").exists():
        cli("evaluate-samples", "--checkpoint", str(run), "--reference", str(data), "--split", "val", "-o", str(report))
    metrics = json.loads((report / "metrics.json").read_text())
    shutil.copyfile(report / "samples.png", ROOT / "docs" / "figures" / f"shapeassembly_samples_{cat}.png")
    manifest = json.loads((data / "manifest.json").read_text())
    log = (run / "metrics.jsonl").read_text().splitlines()
    return {**metrics, "by_split": manifest["by_split"], "train_s": json.loads(log[-1])["time_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=data_root() / "shapeassembly_partnet")
    ap.add_argument("--work", type=Path, default=Path("/tmp/sa_vaes"))
    ap.add_argument("--iterations", type=int, default=5000)
    args = ap.parse_args()
    rows = {cat: one(cat, args.root, args.work, args.iterations) for cat in CATEGORIES}
    lines = ["# Cuboid VAEs on ShapeAssembly PartNet programs: samples against held-out shapes", "",
             f"`.venv/bin/python benchmarks/exp_shapeassembly_vaes.py --work {args.work}` ({machine()}, load "
             f"{os.getloadavg()[0]:.1f}; other jobs shared the machine, so times are upper bounds). `cuboid-vae`, 2 x "
             f"{args.iterations} iterations, the default (unbiased) regulariser and fitted prior; reference: PartNet's "
             "val split; 1,024 union-surface points a shape; MMD-CD in 1e-3. 1-NNA: 0.5 is ideal. Times "
             "(training: from its metrics log; evaluation: its report's) are those of the first run.", "",
             "| category | train / val shapes | 1-NNA-CD | COV-CD | MMD-CD | empty samples | codes: trace/Z, dims for 90% |"
             " train / evaluate s |", "|---|---|---|---|---|---|---|---|"]
    for cat, m in rows.items():
        c = m["spectrum"]["codes"]
        s = f"{m['train_s']:.0f} / {m['seconds']:.0f}"
        lines.append(f"| {cat} | {m['by_split'].get('train', 0)} / {m['by_split'].get('val', 0)} | {m['nna_cd']:.3f} |"
                     f" {m['cov_cd']:.3f} | {1e3 * m['mmd_cd']:.2f} | {m['empty_samples']} |"
                     f" {c['trace_per_dim']:.3f}, {c['dims_90']} | {s} |")
    lines += ["", *[f"![{cat}](../../docs/figures/shapeassembly_samples_{cat}.png)" for cat in CATEGORIES], ""]
    atomic.write_text(RESULTS, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
