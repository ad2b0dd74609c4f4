"""Fit up to K cuboids or superquadrics to one mesh by direct optimisation (no network, no training)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import tyro

from shapehandles.up_axis import UpAxis


def main(
    mesh: tyro.conf.Positional[Path],
    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    handles: Literal["cuboid", "superquadric"] = "superquadric",
    max_handles: int = 16,
    up: UpAxis = "y",
    steps: int = 200,
    resolution: int = 60,
    seed: int = 0,
    quiet: bool = False,
) -> None:
    """Split MESH's voxels into box-like regions, then refine all primitives together so that
    their union matches the mesh's occupancy and surface; drop those that add nothing (docs/fit.md).

    Args:
        mesh: a triangle mesh (.obj, .off, .ply, .stl, .glb, .gltf); soups and small holes are fine.
        output: the handle file to write (.json, shapehandles/1, canonical frame plus the mesh's frame).
        handles: the primitive type.
        max_handles: fit at most this many primitives.
        up: MESH's axis that points up, turned to +Y (z for Z-up CAD / Blender / TOSCA; write negative ones as --up=-z).
        steps: joint refinement steps (Adam).
        resolution: voxel cells along the mesh's longest side for the initial decomposition.
        seed: the seed of every sample the fit draws.
        quiet: no progress bar on stderr.
    """
    import sys
    import time

    from tqdm import tqdm

    from shapehandles.cli.guards import output_file
    from shapehandles.data.meshes import load_mesh
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.fitting.pipeline import FitConfig, fit_mesh
    from shapehandles.fitting.refine import RefineConfig
    from shapehandles.handle_file import HandleSet, save_handles

    output_file(output, (".json",), inputs=(mesh,))
    for name, value, least in (("--max-handles", max_handles, 1), ("--steps", steps, 0), ("--resolution", resolution, 4)):
        if value < least:
            raise ShapeHandlesError(f"{name} must be at least {least}, got {value}")
    start = time.perf_counter()
    m = load_mesh(mesh, up)
    config = FitConfig(max_handles=max_handles, resolution=resolution, refine=RefineConfig(steps=steps), seed=seed)

    def progress(steps):
        return tqdm(steps, desc=f"fit {handles}", unit="step", file=sys.stderr, leave=False, disable=quiet)

    params, summary = fit_mesh(m.vertices, m.faces, handles, config, progress)
    seconds = time.perf_counter() - start
    meta = {"source_path": str(mesh), "method": "fit", "seconds": seconds, **summary}
    save_handles(HandleSet(handles, params, frame=m.frame, meta=meta), output)
    print(f"{output}: {len(params)} {handles}s (of {summary['initial']} initial), "
          f"IoU {summary['fit_iou']:.3f} on the fit's own points, {seconds:.1f} s")
