"""How many mixture components the VAE's prior should have (#15): refit one trained VAE's prior.

A trained ``cuboid-vae`` run is loaded, the mixture prior (:mod:`shapehandles.models.prior`) is
refitted to its training codes with each ``--components`` count and each ``--ranks`` storage in
turn (0: full covariances; r: rank r plus isotropic; the training noise ``c`` added, seed 0, as
training does), and each refit's samples are scored against the ``--split``
(default ``val``: choose on val, report on test) with the metrics of ``evaluate-samples`` and the
copy check of ``exp_vae_prior.py``: the samples' median Chamfer distance to their nearest of 400
seeded training shapes, beside the references' own. The first row is the run's own prior, the
baseline of the ratio column. Prints a Markdown table; writes nothing.

    .venv/bin/python benchmarks/exp_prior_components.py --data GRASS_DIR --checkpoint RUN [--split val] --components 128 256 512 [--ranks 0 32] [--temperature 1.0] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from exp_vae_prior import POINTS, copy_check_clouds, near_train, scores  # noqa: E402

from shapehandles.apps.generate import sample  # noqa: E402
from shapehandles.eval.report import machine  # noqa: E402
from shapehandles.eval.sample_report import split_sets, surface_clouds  # noqa: E402
from shapehandles.inference import load_checkpoint  # noqa: E402
from shapehandles.models.prior import CodePrior  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the run's prepared dataset ('shapehandles prepare grass')")
    ap.add_argument("--checkpoint", type=Path, required=True, help="a finished cuboid-vae run with a fitted prior")
    ap.add_argument("--split", default="val")
    ap.add_argument("--components", type=int, nargs="+", required=True)
    ap.add_argument("--ranks", type=int, nargs="+", default=[0], help="prior storage ranks (0: full)")
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0, help="the samples' and surfaces' seed, as evaluate-samples --seed")
    args = ap.parse_args()
    model = load_checkpoint(args.checkpoint, device="cpu")
    if model.prior_name != "fitted":
        raise SystemExit(f"{args.checkpoint}: not a VAE with a fitted prior")
    refs, train_sets = split_sets(args.data, args.split, "cuboid"), split_sets(args.data, "train", "cuboid")
    ref_clouds = surface_clouds(refs, POINTS, args.seed, 1, "references")
    train_clouds = copy_check_clouds(train_sets)
    codes = model.encode(train_sets).float().cpu()
    run = args.checkpoint if args.checkpoint.is_dir() else args.checkpoint.parent
    c = json.loads((run / "config.json").read_text())["loss"]["vae_c"]  # the training noise the prior adds
    rows = []
    own = model.model.prior
    for k, r in [(None, None)] + [(k, r) for k in args.components for r in args.ranks]:
        model.model.prior = own if k is None else CodePrior(codes.shape[1], k, r).fit(codes, c, seed=0)
        sets = sample(model, len(refs), seed=args.seed, temperature=args.temperature)
        near = near_train(surface_clouds(sets, POINTS, args.seed, 0, "samples"), train_clouds)
        filled = int((model.model.prior.weights > 0).sum())
        label = f"{filled} (the run's), rank {own.rank or 'full'}" if k is None else f"{filled} of {k}, rank {model.model.prior.rank or 'full'}"
        rows.append((label, scores(sets, refs, ref_clouds, args.seed), near))
    base = rows[0][1]["nna_cd"]
    print(f"`{' '.join(sys.argv)}` ({machine()}, load {os.getloadavg()[0]:.1f}); {len(refs)} {args.split} shapes,"
          f" as many samples, seed {args.seed}, temperature {args.temperature}; the references' own near distance"
          f" {1e3 * near_train(ref_clouds, train_clouds):.2f}e-3\n")
    print("| components filled, storage | 1-NNA-CD | COV-CD | MMD-CD (1e-3) | 1-NNA ratio to the run's prior | near (1e-3) |")
    print("|---|---|---|---|---|---|")
    for k, s, near in rows:
        print(f"| {k} | {s['nna_cd']:.3f} | {s['cov_cd']:.3f} | {1e3 * s['mmd_cd']:.2f} | {s['nna_cd'] / base:.2f}"
              f" | {1e3 * near:.2f} |")


if __name__ == "__main__":
    main()
