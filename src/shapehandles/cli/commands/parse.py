"""Parse a mesh or point cloud into a handle file with a trained parser checkpoint.

Meshes (.obj .off .stl .glb .gltf, and .ply with faces) are sampled on their surface; point
clouds are read from .npy, .xyz / .txt (whitespace columns) or a .ply without faces. A point
array has one row per point and at least 3 columns: the first three are x y z, any further
ones (normals, colours) are ignored, whatever the format. The handles come back in the
input's coordinates through the file's frame. Without ``--checkpoint`` a shipped model parses
(``--category`` / ``--handles`` choose it; ``shapehandles models`` lists them). The network runs
in numpy (:mod:`shapehandles.inference_numpy`), so a plain parse never imports torch; ``--refine``
then fits the parsed handles to the input's own points with torch (``shapehandles.apps.refine``;
never worse on its objective, which the file's ``meta.refine`` reports).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import tyro

from shapehandles.up_axis import UpAxis


def main(
    source: tyro.conf.Positional[Path],
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    checkpoint: Path | None = None,
    category: str | None = None,
    handles: Literal["cuboid", "sphere_mesh"] | None = None,
    seed: int = 0,
    num_samples: int = 10000,
    up: UpAxis = "y",
    front: Literal["keep", "auto"] = "keep",
    refine: bool = False,
    steps: int | None = None,
    revive: bool = False,
    views: int = 1,
) -> None:
    """Parse ``source`` with ``checkpoint`` (or a shipped model) and write the handles to ``out``.

    Args:
        source: a mesh or a point-cloud file.
        out: the handle file to write (.json).
        checkpoint: a parser checkpoint (``RUN/checkpoint.safetensors`` or the run folder); none: a shipped model.
        category: the shipped model's category (chair, airplane, ...; ``shapehandles models`` lists them).
        handles: the shipped model's handles, or the handles the checkpoint must give.
        seed: seeds the surface sampling and the resampling to the model's point count.
        num_samples: surface points drawn from a mesh.
        up: SOURCE's axis that points up, turned to +Y (z for Z-up CAD / Blender / TOSCA; write negative ones as --up=-z).
        front: auto: turn SOURCE about its up axis so that its estimated front (a chair's open side, an animal's head, an airplane's nose) faces the way the model's training shapes did (a shipped model's card ``front``: +X for the COSEG-trained chair models; +Z for a checkpoint).
        refine: fit the parsed handles to SOURCE's points (coverage + precision, then pruning; never worse).
        steps: the refinement's Adam steps (default 100; needs --refine).
        revive: with --refine, the handles the parser switched off are candidates too, and come back where they lower the objective (held out: Chamfer-L1 lower for all six shipped models, IoU +0.01 to +0.07 for four, equal for airplanes, -0.01 for cuboid chairs; more handles; up to 1.6 s more for sphere-meshes; docs/models.md).
        views: parse this many views of SOURCE (turned by even steps about +Y, each also mirrored across x = 0; 8: the quarter turns; at most 32) and keep the one whose handles fit SOURCE's points best (the --refine objective); for models trained turned and mirrored, as the shipped sphere-mesh ones are (16: +0.01 to +0.04 IoU, docs/models.md); more than 1 imports torch.
    """
    from shapehandles.cli.ahead import ahead
    from shapehandles.cli.guards import output_file
    from shapehandles.data.points import read_points
    from shapehandles.errors import ShapeHandlesError

    output_file(out, (".json",), inputs=(source, checkpoint))
    if steps is not None and (steps < 1 or not refine):
        raise ShapeHandlesError(f"--steps must be at least 1, got {steps}" if refine else "--steps needs --refine")
    if revive and not refine:
        raise ShapeHandlesError("--revive needs --refine")
    from shapehandles.apps.parse import MAX_VIEWS

    if not 1 <= views <= MAX_VIEWS:
        raise ShapeHandlesError(f"--views must be 1 to {MAX_VIEWS}, got {views}")
    settings = None
    with ahead(read_points, source, num_samples, seed) as pending:  # read and sampled while the model loads
        model, name, facing = _model(checkpoint, category, handles)
        if refine:  # the refinement's module imports torch: it loads while the mesh is read, too
            from shapehandles.apps.refine import RefineSettings

            settings = RefineSettings(seed=seed, revive=revive, **({} if steps is None else {"steps": steps}))
        points = pending.result()
    from shapehandles.apps.parse import parse_surface
    from shapehandles.handle_file import save_handles
    from shapehandles.inference_numpy import MIN_POINTS

    if len(points) < MIN_POINTS:
        raise ShapeHandlesError(f"{source}: too few points to parse ({len(points)}, need at least {MIN_POINTS})")
    parsed = parse_surface(model, points, up, seed=seed, refine=settings,  # the model sees +Y up
                           front=facing if front == "auto" else None, views=views)
    hs, note = parsed.handles, ""
    if views > 1:
        note = f"; best of {views} views: view {hs.meta['views']['chosen']}"
    if parsed.refined is not None:
        hs, summary = parsed.refined, parsed.refined.meta["refine"]
        before, after = summary["objective_before"], summary["objective_after"]
        note += "; nothing to refine" if before is None else (
            f"; refined: objective {before:.4f} -> {after:.4f}, {len(summary['pruned'])} pruned, "
            f"{len(summary['revived'])} revived")
    hs.meta["source"] = str(source)
    if name:
        hs.meta["model"] = name
    save_handles(hs, out)
    print(f"{out}: {hs.num_existing} of {len(hs)} handles exist{note}")


def _model(checkpoint: Path | None, category: str | None, handles: str | None):
    """The parser to use, its shipped name ('' for a checkpoint) and the front its training shapes
    faced (:data:`shapehandles.orient.front.FRONT_NAMES`), or one clear line."""
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.inference_numpy import load_parser
    from shapehandles.pretrained import HANDLES, describe, select, shipped

    if checkpoint is not None and category is not None:
        raise ShapeHandlesError(f"give --checkpoint or --category, not both (shipped models: {describe(shipped())})")
    chosen = select(category, handles) if checkpoint is None else None
    model = load_parser(checkpoint if chosen is None else chosen.weights)
    if chosen is not None:
        c, card = model.config, chosen.card
        if (c.kind, c.handle_type, c.num_handles, c.num_points) != (
            "parser", card["handle_type"], card["num_handles"], card["num_points"]
        ):
            raise ShapeHandlesError(f"{chosen.folder}: its weights do not match its model card (a {c.handle_type} "
                                    f"{c.kind}, N = {c.num_handles}, {c.num_points} points)")
        return model, chosen.name, chosen.front
    if handles is not None and model.handle_type.name != HANDLES[handles]:
        raise ShapeHandlesError(f"{checkpoint}: a {model.handle_type.name} parser, not --handles {handles}")
    return model, "", "z"
