"""Triangle meshes of handle sets, coloured per handle, and export to GLB / OBJ / PLY."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS, HandleSet
from shapehandles.viz.colors import handle_colors

FORMATS = (".glb", ".obj", ".ply")


def handle_meshes(handles: HandleSet, threshold: float = EXISTS) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """``(vertices, faces, handle_index)`` for every existing handle, canonical frame."""
    ht = handles.handle_type
    keep = np.flatnonzero(handles.existence > threshold)
    return [(*ht.mesh(handles.params[i]), int(i)) for i in keep]


def handles_to_trimesh(handles: HandleSet, threshold: float = EXISTS, source_frame: bool = False):
    """One ``trimesh.Trimesh`` of all existing handles with per-face colours.

    ``source_frame`` maps the vertices back to the source's coordinates with the file's frame.
    """
    import trimesh

    parts = handle_meshes(handles, threshold)
    if not parts:
        raise ShapeHandlesError("the handle set has no existing handles (existence > 0.5) to mesh")
    colors = handle_colors(len(handles))
    vs, fs, cs, off = [], [], [], 0
    for v, f, i in parts:
        vs.append(v)
        fs.append(f + off)
        cs.append(np.repeat(colors[i][None], len(f), axis=0))
        off += len(v)
    v = np.concatenate(vs)
    if source_frame and handles.frame is not None:
        v = handles.frame.to_source(v)
    return trimesh.Trimesh(v, np.concatenate(fs), face_colors=np.concatenate(cs), process=False)


def export_handles(handles: HandleSet, path: str | os.PathLike, source_frame: bool = False) -> Path:
    """Write the handle meshes to ``path`` (format from the suffix: .glb, .obj or .ply), atomically."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in FORMATS:
        raise ShapeHandlesError(f"cannot export to {p}: use one of {', '.join(FORMATS)}")
    if not (handles.existence > EXISTS).any():
        raise ShapeHandlesError(f"cannot export to {p}: the handle set has no existing handle (existence > {EXISTS}) to mesh")
    mesh = handles_to_trimesh(handles, source_frame=source_frame)
    data = mesh.export(file_type=suffix[1:])
    atomic.write_bytes(p, data if isinstance(data, bytes) else data.encode("utf-8"))
    return p
