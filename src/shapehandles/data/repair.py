"""Messy meshes (polygon soups, holes, self-intersections): a closed, manifold stand-in and the
visible surface.

Mesh-connectivity algorithms (the SQEM edge collapse) need a closed manifold; most real meshes
(``infomr``) are soups. :func:`repair_soup` rebuilds one on a grid (``RESOLUTION`` cells along
the longest side) and extracts the zero level set with marching cubes (libigl). The field is the
distance to the soup, negative where the generalised winding number says "inside" (|w| > 0.5:
robust to holes, duplicate vertices and intersecting parts), so solids keep their volume. Open
sheets (a wing or a seat given as one surface) enclose nothing and would vanish, and so would
slabs thinner than a cell: faces with no solid ``THIN_CELLS`` cells deep on either side are
thickened into shells ``OFFSET_CELLS`` cells deep on each side, which the grid always resolves.
The choice and its measurements are in ``docs/data.md`` ("Polygon soups"). A mesh that is
already closed and manifold is left as it is.

:func:`visible_points` samples a soup's surface where a viewer could see it: a sample on an
internal face (inside another part) is enclosed on both sides (|winding number| > ``ENCLOSED``
just in front of and just behind the face) and is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapehandles.data.meshes import check_mesh
from shapehandles.errors import ShapeHandlesError

RESOLUTION = 64  # grid cells along the bounding box's longest side (see module docstring)
OFFSET_CELLS = 1.0  # thin parts become shells this many cells thick on each side
NEAR_CELLS = 5.0  # fine grid points computed exactly: coarse neighbour (<= 1.8 cells away) this near
THIN_CELLS = 2.0  # a face with no solid this many cells deep on either side belongs to a thin part
SIDE_STEP = 1e-4  # relative to the bounding-box diagonal: how far in front of / behind a face to look
ENCLOSED = 0.75  # |winding number| above it: inside a solid (>= 1), not just beside an open sheet (<= 0.5)
MAX_ROUNDS = 20  # sampling rounds before a soup with (almost) no visible surface is an error


@dataclass
class Repair:
    """A closed manifold triangle mesh standing in for a soup, and how it was made."""

    vertices: np.ndarray  # (V, 3) float64, same coordinates as the input
    faces: np.ndarray  # (F, 3) int64, outward oriented
    info: dict  # "method", "resolution", "sheet_offset", "sheet_faces", input and output face counts


def is_closed_manifold(faces: np.ndarray) -> bool:
    """Whether every directed edge appears once and its reverse once: each edge is shared by exactly
    two faces, consistently oriented (PSB and COSEG meshes are; soups and open meshes are not)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0 or (f[:, 0] == f[:, 1]).any() or (f[:, 1] == f[:, 2]).any() or (f[:, 0] == f[:, 2]).any():
        return False
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    n = int(f.max()) + 1
    directed = np.sort(a * n + b)
    if (directed[1:] == directed[:-1]).any():
        return False
    reverse = np.sort(b * n + a)
    return bool(np.array_equal(directed, reverse))


def _winding(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    import igl

    return igl.fast_winding_number(
        np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(points, dtype=np.float64),
    )


def _open(v: np.ndarray, f: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether each point is not enclosed (|winding number| <= ``ENCLOSED``)."""
    return np.abs(_winding(v, f, points)) <= ENCLOSED


def _open_side(
    v: np.ndarray, f: np.ndarray, points: np.ndarray, face: np.ndarray, step: float, both: bool
) -> np.ndarray:
    """Whether the point ``step`` in front of ``points`` (lying on faces ``face``) is not enclosed,
    and (``both``) or else (not ``both``) the point ``step`` behind them. The second side is
    queried only where it can change the answer: about 40 % fewer winding numbers on a soup."""
    t = v[f[face]]
    normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    off = step * normal / np.where(length > 0, length, 1.0)
    ok = _open(v, f, points + off)
    rest = np.flatnonzero(ok if both else ~ok)
    ok[rest] = _open(v, f, points[rest] - off[rest])
    return ok


def repair_soup(vertices: np.ndarray, faces: np.ndarray, resolution: int = RESOLUTION) -> Repair:
    """A closed manifold mesh around a soup (see the module docstring), in the input's coordinates."""
    import igl

    v, f = check_mesh(vertices, faces, "mesh repair")
    lo, hi = v[f.reshape(-1)].min(0), v[f.reshape(-1)].max(0)
    cell = float((hi - lo).max()) / resolution
    offset = OFFSET_CELLS * cell
    pad = offset + 2 * cell  # the level set stays strictly inside the grid: the result is closed
    dims = np.ceil((hi - lo + 2 * pad) / cell).astype(np.int64) + 1
    axes = [lo[d] - pad + cell * np.arange(dims[d]) for d in range(3)]
    grid = _points(axes)
    field = _signed_distance(v, f, axes, cell)
    centroid = v[f].mean(axis=1)
    # no solid THIN_CELLS deep on either side
    sheet = f[_open_side(v, f, centroid, np.arange(len(f)), THIN_CELLS * cell, both=True)]
    near = np.flatnonzero(np.abs(field) < offset + 2 * cell)  # farther, the shells cannot change the sign
    if len(sheet) and len(near):
        to_sheet = np.sqrt(igl.point_mesh_squared_distance(grid[near], v, np.ascontiguousarray(sheet))[0])
        field[near] = np.minimum(field[near], to_sheet - offset)
    mv, mf, _ = igl.marching_cubes(field, grid, int(dims[0]), int(dims[1]), int(dims[2]), 0.0)
    if len(mf) == 0:
        raise ShapeHandlesError("mesh repair: the grid found no surface (the mesh is smaller than one cell)")
    mv, mf = _weld(np.asarray(mv), np.asarray(mf, dtype=np.int64))
    t = mv[mf]
    if np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) < 0:
        mf = mf[:, ::-1].copy()
    info = {
        "method": "winding-number-grid+marching-cubes",
        "resolution": int(resolution),
        "sheet_offset": float(offset),
        "sheet_faces": int(len(sheet)),
        "input_faces": int(len(f)),
        "faces": int(len(mf)),
    }
    return Repair(mv, mf, info)


def _points(axes: list[np.ndarray]) -> np.ndarray:
    """The grid's points ``(nx * ny * nz, 3)``, x fastest (as libigl's marching cubes indexes them)."""
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.stack([x.reshape(-1), y.reshape(-1), z.reshape(-1)], axis=1)


def _signed_distance(v: np.ndarray, f: np.ndarray, axes: list[np.ndarray], cell: float) -> np.ndarray:
    """Distance to the soup on the grid, negative where |winding number| > 0.5.

    Exact (libigl) at every other grid point, and at the points whose nearest such point is less
    than ``NEAR_CELLS`` cells from the surface; the rest take their nearest coarse point's value.
    No surface lies between the two, and the winding number only jumps across the surface, so
    the sign is kept (up to where it is near 0.5 anyway), and the value only matters near the
    level sets. About a third of the exact queries.
    """
    import igl

    def exact(points: np.ndarray) -> np.ndarray:
        d = np.sqrt(igl.point_mesh_squared_distance(points, v, f)[0])
        return np.where(np.abs(_winding(v, f, points)) > 0.5, -d, d)

    coarse = exact(_points([a[::2] for a in axes])).reshape(len(axes[2][::2]), len(axes[1][::2]), len(axes[0][::2]))
    iz, iy, ix = (np.arange(len(a)) // 2 for a in axes[::-1])
    field = coarse[np.ix_(iz, iy, ix)].reshape(-1)
    near = np.flatnonzero(np.abs(field) < NEAR_CELLS * cell)
    field[near] = exact(_points(axes)[near])
    return field


def _weld(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices (marching cubes may emit a grid edge's vertex twice) and drop the
    faces that collapse."""
    _, first, label = np.unique(np.round(vertices, 12), axis=0, return_index=True, return_inverse=True)
    f = label.reshape(-1)[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return vertices[first], f


def closed_or_repaired(vertices: np.ndarray, faces: np.ndarray, resolution: int = RESOLUTION) -> Repair | None:
    """``None`` for a mesh that is already closed and manifold (use it as it is), else its repair."""
    if is_closed_manifold(faces):
        return None
    return repair_soup(vertices, faces, resolution)


def visible_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` area-weighted samples ``(n, 3)`` float32 on the visible part of a soup's surface.

    A candidate on face ``t`` is kept when one of the two points ``SIDE_STEP`` in front of and
    behind it along the face normal is not enclosed (|winding number| <= ``ENCLOSED``): outer
    faces and open sheets pass, faces buried inside another part do not.
    """
    from shapehandles.data.points import sample_with_faces

    v, f = check_mesh(vertices, faces, "visible surface")
    step = SIDE_STEP * float(np.linalg.norm(v.max(0) - v.min(0)))
    rng = np.random.default_rng(seed)
    kept: list[np.ndarray] = []
    have = 0
    for _ in range(MAX_ROUNDS):
        cand, idx = sample_with_faces(v, f, 2 * n, rng)
        ok = _open_side(v, f, cand, idx, step, both=False)
        kept.append(cand[ok])
        have += int(ok.sum())
        if have >= n:
            return np.concatenate(kept)[:n].astype(np.float32)
    raise ShapeHandlesError("the mesh has (almost) no visible surface to sample (every face is enclosed)")
