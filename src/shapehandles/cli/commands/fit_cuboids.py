"""Fit one PCA cuboid per part of a segmented mesh (at most 30, largest by volume) and write a handle file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

from shapehandles.up_axis import UpAxis


def main(
    mesh: tyro.conf.Positional[Path],
    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    segmentation: Path | None = None,
    max_cuboids: int = 30,
    up: UpAxis = "y",
    split_parts: float = 0.0,
) -> None:
    """Fit PCA cuboids to the parts of MESH.

    Args:
        mesh: a mesh file (OBJ, OFF, PLY, STL, GLB), or a PartNet shape folder (objs/ and
            result_after_merging.json; then no --segmentation is needed).
        output: the handle file to write (.json, shapehandles/1, canonical frame of MESH).
        segmentation: a per-face label file (PSB .seg: one integer per face), or a folder of
            per-part meshes in MESH's coordinates (PartNet objs/ with its result_after_merging.json,
            or any folder with one mesh per part).
        max_cuboids: keep this many boxes at most, the largest by volume (the paper: 30).
        up: MESH's axis that points up, turned to +Y (z for Z-up CAD / Blender / TOSCA; write negative ones as --up=-z).
        split_parts: split each part whose box is mostly empty into pieces while the pieces' boxes hold less than this share of its volume (0: one box per part, the paper's; see prepare --split-parts).
    """
    from shapehandles.cli.guards import output_file
    from shapehandles.data.cuboids import CuboidFitConfig, fit_part_cuboids, read_seg
    from shapehandles.data.meshes import load_mesh, mesh_from_arrays
    from shapehandles.data.sources.base import concat_parts
    from shapehandles.data.sources.partnet import part_meshes_from_folder
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.handle_file import HandleSet, save_handles

    output_file(output, (".json",), inputs=(mesh, segmentation))
    if max_cuboids < 1:
        raise ShapeHandlesError(f"--max-cuboids must be at least 1, got {max_cuboids}")
    config = CuboidFitConfig(max_cuboids=max_cuboids, split_ratio=split_parts)
    config.check()
    if mesh.is_dir():
        if segmentation is not None:
            raise ShapeHandlesError(f"{mesh} is a shape folder of parts: drop --segmentation")
        parts, _ = part_meshes_from_folder(mesh)
        v, f, labels = concat_parts(parts)
        m = mesh_from_arrays(v, f, where=str(mesh), up=up)
    else:
        if segmentation is None:
            raise ShapeHandlesError("--segmentation is required for a mesh file (a .seg file or a folder of part meshes)")
        m = load_mesh(mesh, up)
        if segmentation.is_dir():
            parts, _ = part_meshes_from_folder(segmentation)
            v, f, labels = concat_parts(parts)
            v = m.frame.to_canonical(v)  # the parts are in MESH's coordinates
            m = type(m)(v, f, m.frame, m.source)
        else:
            labels = read_seg(segmentation, len(m.faces), m.face_map)
    hs, parts_count = fit_part_cuboids(m.vertices, m.faces, labels, config)
    meta = {**hs.meta, "source_path": str(mesh), "segmentation": str(segmentation) if segmentation else None,
            "kept": int(len(hs.params))}
    save_handles(HandleSet("cuboid", hs.params, frame=m.frame, meta=meta), output)
    print(f"{output}: {len(hs.params)} cuboids from {parts_count} {'pieces of parts' if split_parts else 'parts'}" + (
        f" (kept the {max_cuboids} largest)" if parts_count > max_cuboids else ""))
