"""Prepare a dataset: handle supervision and point clouds for every shape of a source (resumable, shardable)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import tyro

from shapehandles.up_axis import UpAxis


def main(
    source: tyro.conf.Positional[Literal["psb", "coseg", "grass", "partnet", "shapeassembly", "shapenet", "folder", "procedural"]],
    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    root: Path | None = None,
    handles: Literal["cuboid", "superquadric", "sphere_mesh"] = "cuboid",
    points: int = 1024,
    workers: int = 1,
    shard: str | None = None,
    count: int = 1000,
    seed: int = 0,
    categories: tuple[str, ...] = (),
    category: str | None = None,
    category_map: str | None = None,
    max_cuboids: int = 30,
    limit: int | None = None,
    timeout: float = 300.0,
    quiet: bool = False,
    up: UpAxis = "y",
    front: Literal["keep", "auto"] = "keep",
    split_parts: float = 0.0,
    hausdorff: float = 0.2,
    max_spheres: int = 40,
) -> None:
    """Write OUTPUT/shapes/<id>.json + <id>.points.npy per shape and OUTPUT/manifest.json.

    A rerun skips finished shapes and retries failed ones; one bad shape never stops the run, but
    a failed write (a full disk) does, and a run that prepares no shape at all exits with an error.

    Args:
        source: where the shapes come from (see docs/data.md).
        output: the dataset folder to write (or resume).
        root: the source's data: the PSB folder, the COSEG folder (meshes/ and seg/), the GRASS .mat file,
            PartNet's data_v0, the ShapeAssembly folder (programs/, data_splits/), a ShapeNetCore folder, or your
            folder of meshes. PSB, COSEG, GRASS and ShapeAssembly default
            to $SHAPEHANDLES_DATA (../shared/data).
        handles: the supervision: PCA cuboids or superquadrics (PCA cuboids refined to the parts' surfaces)
            from part segmentations, or adaptive sphere-meshes.
        points: surface points per shape (the networks use 1024).
        workers: local worker processes.
        shard: i/n (0 <= i < n): process every n-th shape starting at the i-th, e.g. a job-array index.
        count: procedural shapes to generate.
        seed: the seed of everything random (procedural shapes, samples, the seeded split).
        categories: only these categories (procedural: which ones to generate).
        category: folder: every mesh gets this category (a flat folder such as TOSCA: animal).
        category_map: folder: class folder name -> category, e.g. Jet=airplane,Biplane=airplane (other
            folders keep their name), or "infomr" (the built-in map, also used when every class folder is an infomr class).
        max_cuboids: keep at most this many cuboids (or superquadrics) per shape, the largest by volume (the paper: 30).
        limit: only the first N shapes of the (category-filtered) listing, e.g. for a quick try.
        timeout: seconds per shape (0: no limit); a shape over it is recorded as failed and the run goes on.
        quiet: no progress bar.
        up: the meshes' axis that points up, turned to +Y (z for Z-up CAD / Blender / TOSCA; write negative ones as --up=-z).
        front: auto: turn each upright mesh about +Y so that its estimated front (a chair's open side, an animal's head, an airplane's nose) faces +Z, so that shapes facing any way train as one.
        split_parts: cuboids / superquadrics: split each part whose box is mostly empty (four legs and their stretchers under one label) into pieces, cut by a plane across its box, while the pieces' boxes hold less than this share of its volume (0: one per part, the paper's; COSEG: 0.6; docs/data.md).
        hausdorff: sphere-meshes: add spheres until the two-sided Hausdorff distance to the mesh is under this (the paper: 0.2, canonical units).
        max_spheres: sphere-meshes: stop adding spheres here even if the bound is not met (the paper: 40).
    """
    import sys

    from shapehandles.data.prepare import RecordSettings, list_source, prepare
    from shapehandles.errors import ShapeHandlesError

    settings = RecordSettings(source=source, handles=handles, points=points, seed=seed, max_cuboids=max_cuboids, up=up,
                              front=front, split_parts=split_parts, hausdorff=hausdorff, max_spheres=max_spheres)
    settings.check()
    parsed_shard = None
    if shard is not None:
        try:
            i, n = (int(x) for x in shard.split("/"))
        except ValueError:
            raise ShapeHandlesError(f"--shard must look like i/n (e.g. 0/4), got {shard!r}") from None
        parsed_shard = (i, n)
    root, items = list_source(source, root, count, seed, tuple(categories), category, category_map)
    if limit is not None:
        items = items[: max(limit, 0)]
    run_info = {"root": str(root) if root else None, "categories": list(categories), "count": count if source == "procedural" else None,
                "limit": limit, "argv": sys.argv[1:]}
    m = prepare(items, settings, output, workers=workers, shard=parsed_shard, progress=not quiet, run_info=run_info,
                timeout=timeout)
    c = m["counts"]
    extra = f", {c['dropped_degenerate_boxes']} degenerate boxes dropped" if "dropped_degenerate_boxes" in c else ""
    print(f"{output}: {c['done']} of {c['total']} shapes done, {c['failed']} failed, {c['pending']} pending{extra}")
    for f in m["failures"][:10]:
        print(f"  failed {f['id']}: {f['reason']}", file=sys.stderr)
    if len(m["failures"]) > 10:
        print(f"  ... and {len(m['failures']) - 10} more (see {output / 'manifest.json'})", file=sys.stderr)
