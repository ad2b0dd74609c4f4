"""Sample handle sets from a VAE checkpoint (z ~ its prior): handle files, GLB meshes and a grid PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import tyro


def main(
    checkpoint: Path,
    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    n: Annotated[int, tyro.conf.arg(aliases=("-n",))] = 16,
    seed: int = 0,
    temperature: float = 1.0,
    prior: Literal["auto", "fitted", "standard"] = "auto",
    view: str = "iso",
    cell: tuple[int, int] = (256, 256),
) -> None:
    """Decode N random codes and write OUTPUT/sample_XX.{json,glb}, samples.png and metrics.json.

    Args:
        checkpoint: a VAE (or auto-encoder) checkpoint file or run folder.
        output: the folder to write into (created if missing; its results land all together or not at all).
        n: how many sets to sample.
        seed: seed of the codes (the same seed gives the same sets).
        temperature: spread of the codes around the prior's centre (1 = the prior; smaller = more typical shapes).
        prior: fitted (a Gaussian fitted to the training codes, stored in checkpoints trained since it
            exists), standard (the paper's N(0, I)) or auto (fitted where the checkpoint has it).
        view: camera of the grid picture (see 'shapehandles render --help').
        cell: width and height of one picture in the grid.
    """
    from shapehandles.apps import sample
    from shapehandles.apps.outputs import load_model, results_folder, write_app, write_metrics
    from shapehandles.cli.guards import output_folder
    from shapehandles.viz.gallery import handles_grid
    from shapehandles.viz.render import parse_view

    output_folder(output, inputs=(checkpoint,))
    parse_view(view)
    model = load_model(checkpoint, "sampling")
    sets = sample(model, n, seed=seed, temperature=temperature, prior=prior)
    caps = [f"#{k} ({hs.num_existing} handles)" for k, hs in enumerate(sets)]
    with results_folder(output, inputs=(checkpoint,)) as stage:
        rows = write_app(stage, sets, "sample", stage / "samples.png", handles_grid(sets, caps, cell=cell, view=view))
        write_metrics(stage, {"app": "sample", "checkpoint": checkpoint, "seed": seed, "temperature": temperature,
                              "prior": sets[0].meta["prior"], "sets": rows})
    print(f"wrote {n} samples to {output} (samples.png, sample_*.json/.glb, metrics.json)")
