"""Polygon meshes (OBJ, OFF): read them in file face order and fan-triangulate, keeping a
map from every triangle back to the file's face.

Per-face labels (a PSB-style ``.seg``) index the file's faces, so a quad or pentagon must
take its label to all of its triangles. trimesh triangulates polygons too, but regroups them
(all quads' first halves, then their second halves) and cannot read mixed-size OFF polygons,
so these two text formats are parsed here (``data.meshes`` reads every OBJ through here when it
is not a plain triangle file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from shapehandles.errors import ShapeHandlesError

_OFF_HEADER = re.compile(r"^(?:ST)?C?N?OFF$")


@dataclass(frozen=True)
class FaceMap:
    """Which face of the file each triangle comes from (for files with non-triangle faces)."""

    source: np.ndarray  # (F,) int64: the file face of each triangle, in triangle order
    count: int  # faces in the file

    def expand(self, labels: np.ndarray) -> np.ndarray:
        """Per-file-face ``labels (count,)`` -> per-triangle labels ``(F,)``."""
        return np.asarray(labels)[self.source]


def fan_triangulate(polygons: list[list[int]]) -> tuple[np.ndarray, FaceMap | None]:
    """Triangles ``(F, 3)`` of ``polygons`` in order (fan from each polygon's first corner), and
    the map back to the polygons (``None`` when every polygon is already a triangle)."""
    sizes = np.array([len(p) for p in polygons], dtype=np.int64)
    if len(sizes) and np.all(sizes == 3):
        return np.array(polygons, dtype=np.int64), None
    tris = [(p[0], p[j], p[j + 1]) for p in polygons for j in range(1, len(p) - 1)]
    source = np.repeat(np.arange(len(polygons), dtype=np.int64), np.maximum(sizes - 2, 0))
    return np.array(tris, dtype=np.int64).reshape(-1, 3), FaceMap(source, len(polygons))


def read_obj_polygons(data: bytes, where: str) -> tuple[np.ndarray, list[list[int]]]:
    """Vertices ``(V, 3)`` and 0-based polygons of an OBJ file (``v`` and ``f`` lines; the rest is ignored)."""
    text = data.decode("utf-8", errors="replace").replace("\\\n", " ")
    verts: list[list[str]] = []
    polys: list[list[int]] = []
    for n, line in enumerate(text.splitlines(), 1):
        tok = line.split("#", 1)[0].split()
        if not tok or tok[0] not in ("v", "f"):
            continue
        try:
            if tok[0] == "v":
                verts.append([float(t) for t in tok[1:4]])
                if len(verts[-1]) != 3:
                    raise ValueError("a vertex needs 3 coordinates")
            else:
                idx = [int(t.split("/", 1)[0]) for t in tok[1:]]
                if 0 in idx:
                    raise ValueError("OBJ indices start at 1")
                polys.append([i - 1 if i > 0 else len(verts) + i for i in idx])
        except ValueError as e:
            raise ShapeHandlesError(f"cannot read {where} as OBJ (line {n}: {e})") from None
    return np.array(verts, dtype=np.float64).reshape(-1, 3), polys


def read_off_polygons(data: bytes) -> tuple[np.ndarray, list[list[int]]] | None:
    """Vertices and polygons of a text OFF file, one vertex or face per line (colours after them
    are ignored), or ``None`` when it is not laid out that way (binary, malformed)."""
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        return None
    rows = [r for r in (line.split("#", 1)[0].split() for line in text.splitlines()) if r]
    if not rows or not _OFF_HEADER.match(rows[0][0]):
        return None
    counts, start = (rows[0][1:], 1) if len(rows[0]) > 1 else ((rows[1] if len(rows) > 1 else []), 2)
    try:
        nv, nf = int(counts[0]), int(counts[1])
        vrows, frows = rows[start:start + nv], rows[start + nv:start + nv + nf]
        if nv < 0 or nf < 0 or len(vrows) != nv or len(frows) != nf or any(len(r) < 3 for r in vrows):
            return None
        verts = np.array([r[:3] for r in vrows], dtype=np.float64).reshape(-1, 3)
        polys = [[int(t) for t in r[1:1 + int(r[0])]] for r in frows]
    except (IndexError, ValueError):
        return None
    if any(len(p) != int(r[0]) for p, r in zip(polys, frows)):
        return None
    return verts, polys
