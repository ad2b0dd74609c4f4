"""Redraw docs/figures/applications/{samples,interpolation,completion,editing}.png from a VAE run.

The demo's figure code (:func:`shapehandles.apps.demo.figures.app_figures`) on a trained cuboid VAE
and the held-out shapes of its prepared dataset (the first 16 of ``--split``):

    .venv/bin/python scripts/fig_applications.py RUN DATA [--split test] [--seed 1]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from shapehandles.apps.demo.figures import app_figures
from shapehandles.eval.sample_report import split_sets
from shapehandles.inference import load_checkpoint

FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "applications"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a cuboid VAE run folder or checkpoint")
    ap.add_argument("data", type=Path, help="its prepared dataset")
    ap.add_argument("--split", default="test")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    vae = load_checkpoint(args.run, device="cpu")
    tests = split_sets(args.data, args.split, vae.handle_type.name)[:16]
    with tempfile.TemporaryDirectory() as tmp:
        figs = app_figures(vae, tests, Path(tmp), args.seed)
        for path in figs.values():
            shutil.copyfile(path, FIGURES / path.name)
            print(FIGURES / path.name)


if __name__ == "__main__":
    main()
