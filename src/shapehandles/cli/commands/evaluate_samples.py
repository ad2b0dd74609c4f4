"""Score a VAE's samples against held-out shapes: MMD-CD, COV-CD, 1-NNA-CD and the code spectrum."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import tyro


def main(
    checkpoint: Path,
    reference: Path,
    n: Annotated[int | None, tyro.conf.arg(aliases=("-n",))] = None,
    split: str = "test",
    points: int = 1024,
    seed: int = 0,
    prior: Literal["auto", "fitted", "standard"] = "auto",
    output: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None,
) -> None:
    """Print one JSON line of sample-quality metrics; with -o also write a report folder.

    The N samples and the reference shapes are both turned into POINTS samples on the boundary of
    the union of their handles; the metrics use the squared Chamfer distance (docs/generation.md).

    Args:
        checkpoint: a VAE checkpoint file or run folder (kind 'vae': an auto-encoder has no prior).
        reference: a prepared dataset folder ('shapehandles prepare'); its SPLIT is the reference set.
        n: how many samples to draw (default: as many as there are reference shapes).
        split: the dataset split of the reference shapes (the held-out 'test' by default).
        points: surface samples per shape.
        seed: seed of the codes and of the surface samples.
        prior: the codes' distribution, as for 'shapehandles sample' (auto: the fitted prior where the checkpoint has one).
        output: a folder for metrics.json, report.md, spectrum.png and samples.png (landing all together or not at all).
    """
    import json

    from shapehandles.data.handle_dataset import SPLITS
    from shapehandles.errors import ShapeHandlesError

    if n is not None and n < 1:
        raise ShapeHandlesError(f"-n must be at least 1, got {n}")
    if points < 1:
        raise ShapeHandlesError(f"--points must be at least 1, got {points}")
    if split not in SPLITS:
        raise ShapeHandlesError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    if output is not None:
        from shapehandles.cli.guards import output_folder

        output_folder(output, inputs=(checkpoint, reference))
    if not (reference / "shapes").is_dir():
        raise ShapeHandlesError(f"--reference {reference} is not a prepared dataset "
                                "(no shapes/ folder; see 'shapehandles prepare')")

    from shapehandles.apps.outputs import load_model, results_folder
    from shapehandles.eval.sample_report import evaluate, write_report

    model = load_model(checkpoint, "evaluate-samples")
    if model.kind != "vae":
        raise ShapeHandlesError(f"{checkpoint} is a {model.kind!r} model; evaluate-samples needs a 'vae' checkpoint "
                                "(an auto-encoder has no prior to sample from)")
    ev = evaluate(model, reference, n, split, points, seed, prior)
    if output is not None:
        with results_folder(output, inputs=(checkpoint, reference)) as stage:
            write_report(stage, ev, {"checkpoint": str(checkpoint), "reference": str(reference)})
    print(json.dumps(ev.metrics))
