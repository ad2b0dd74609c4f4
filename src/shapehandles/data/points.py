"""Point clouds of a loaded shape, in the canonical frame.

A plain mesh is sampled area-weighted on its surface. A shape made of overlapping closed
parts (procedural shapes, GRASS boxes) is sampled on the surface of the **union**: samples
that fall inside another part (generalised winding number > 0.5) are rejected, so the
cloud looks like a scan of the solid rather than showing its internal faces. A mesh that is
not closed (a polygon soup) is sampled on its visible surface in the same spirit
(:func:`shapehandles.data.repair.visible_points`); closed meshes are sampled as they are.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapehandles.data.meshes import MESH_SUFFIXES, face_areas, load_mesh, sample_surface
from shapehandles.data.repair import is_closed_manifold, visible_points
from shapehandles.data.sources.base import Shape
from shapehandles.errors import ShapeHandlesError

MAX_ROUNDS = 20


def sample_with_faces(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    area = face_areas(v, f)
    idx = rng.choice(len(f), size=n, p=area / area.sum())
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    t = v[f[idx]]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0]), idx


def union_surface_points(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, n: int, seed: int = 0
) -> np.ndarray:
    """``n`` uniform samples on the surface of the union of closed parts (one label per part)."""
    import igl

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    parts = [(lab, np.ascontiguousarray(f[labels == lab])) for lab in np.unique(labels)]
    rng = np.random.default_rng(seed)
    kept: list[np.ndarray] = []
    have = 0
    for _ in range(MAX_ROUNDS):
        cand, idx = sample_with_faces(v, f, 2 * n, rng)
        owner = labels[idx]
        ok = np.ones(len(cand), bool)
        for lab, pf in parts:
            other = owner != lab
            if other.any():
                w = igl.fast_winding_number(v, pf, np.ascontiguousarray(cand[other]))
                ok[np.flatnonzero(other)[np.abs(w) > 0.5]] = False
        kept.append(cand[ok])
        have += int(ok.sum())
        if have >= n:
            return np.concatenate(kept)[:n].astype(np.float32)
    raise ShapeHandlesError("the union of the parts has (almost) no outer surface to sample")


def shape_points(shape: Shape, n: int, seed: int = 0) -> np.ndarray:
    """The shape's ``(n, 3)`` float32 point cloud in the canonical frame (see module docstring)."""
    m = shape.mesh
    if shape.closed_parts and shape.labels is not None:
        return union_surface_points(m.vertices, m.faces, shape.labels, n, seed)
    return mesh_points(m.vertices, m.faces, n, seed)


def mesh_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` float32 samples on a mesh as a scan would see it: a closed mesh's whole surface, a
    soup's visible surface only (never its internal faces)."""
    if is_closed_manifold(faces):
        return sample_surface(vertices, faces, n, seed)
    return visible_points(vertices, faces, n, seed)


POINT_SUFFIXES = (".npy", ".xyz", ".txt", ".ply")


def read_point_file(path: str | os.PathLike) -> np.ndarray | None:
    """A point cloud ``(N, 3)`` float64 from ``.npy`` / ``.xyz`` / ``.txt`` / a faceless ``.ply``,
    in the file's own coordinates; ``None`` when the file is a mesh (any other suffix, or a PLY
    with faces). One rule for every format: a row per point, at least 3 columns, the first
    three are x y z and further ones (normals, colours) are dropped. Unreadable or malformed
    point files raise one clear error."""
    p = Path(path)
    if not p.exists():
        raise ShapeHandlesError(f"input not found: {p}")
    suffix = p.suffix.lower()
    if suffix == ".npy":
        try:
            pts = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise ShapeHandlesError(f"{p}: not a readable .npy array ({' '.join(str(e).split())[:160]})") from None
    elif suffix in (".xyz", ".txt"):
        try:
            pts = np.loadtxt(p, ndmin=2)[:, :3]
        except (ValueError, IndexError) as e:
            raise ShapeHandlesError(f"{p}: not a whitespace-separated x y z table ({e})") from None
    elif suffix == ".ply" and _ply_without_faces(p):
        import trimesh

        try:
            pts = np.asarray(trimesh.load(p, file_type="ply", process=False).vertices)
        except Exception as e:  # noqa: BLE001 - trimesh raises many types on corrupt files
            raise ShapeHandlesError(f"cannot read {p}: {' '.join(str(e).split())[:160] or type(e).__name__}") from None
    else:
        return None
    if pts.ndim != 2 or pts.shape[1] < 3 or len(pts) == 0 or not np.issubdtype(pts.dtype, np.number):
        raise ShapeHandlesError(
            f"{p}: a point cloud needs a numeric row per point with at least 3 columns (x y z, further columns "
            f"ignored), got {pts.dtype} {pts.shape}"
        )
    return np.asarray(pts[:, :3], dtype=np.float64)


def _ply_without_faces(p: Path) -> bool:
    """Whether a PLY header declares no (or zero) faces: then it is a point cloud."""
    with open(p, "rb") as f:
        head = f.read(4096).split(b"end_header")[0].decode("latin-1")
    for line in head.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[:2] == ["element", "face"]:
            return parts[2] == "0"
    return True


def read_points(path: str | os.PathLike, num_samples: int = 10000, seed: int = 0) -> np.ndarray:
    """Points ``(N, 3)`` from a point file, or ``num_samples`` surface samples of a mesh file
    (for a soup, its visible surface), in the file's own coordinates."""
    p = Path(path)
    pts = read_point_file(p)
    if pts is not None:
        return pts
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise ShapeHandlesError(f"{p}: unsupported input type {p.suffix.lower()!r} (meshes: {', '.join(MESH_SUFFIXES)}; "
                                f"points: {' '.join(POINT_SUFFIXES)})")
    mesh = load_mesh(p)
    return mesh.frame.to_source(mesh_points(mesh.vertices, mesh.faces, num_samples, seed))
