"""PCA cuboids from part segmentations (the paper's PartNet pipeline, Sec. 4.1).

For each part: the area-weighted covariance of its surface gives the centroid and the
principal directions (the axes, made right-handed). It is computed exactly per triangle -
the limit of infinitely many area-weighted surface samples, so neither tessellation (as
with raw vertices) nor sampling noise tilts the axes; the part's vertices projected on those axes give the
extents, so the box contains the whole part. Then the largest boxes by volume are kept
(the paper keeps at most 30). Parameters follow the core: ``c, l`` (half-extents), ``r1, r2``
with ``R``'s columns the box axes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet
from shapehandles.data.meshes import face_areas
from shapehandles.data.polygons import FaceMap


@dataclass(frozen=True)
class CuboidFitConfig:
    """How parts become boxes. Defaults are the paper's (at most 30 boxes, largest by volume)."""

    max_cuboids: int = 30
    ambiguity_ratio: float = 0.9  # variances closer than this ratio: axes in their plane are arbitrary
    min_half_extent: float = 0.005  # flat parts (a single planar face) get this thickness, canonical units


def surface_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(3,)`` and covariance ``(3, 3)`` of the uniform (area) measure on a triangle mesh.

    Per triangle ``a, b, c`` of area ``A``: ``int x dA = A (a+b+c)/3`` and
    ``int x x^T dA = A/12 (s s^T + a a^T + b b^T + c c^T)`` with ``s = a+b+c``.
    """
    t = vertices[faces]  # (F, 3, 3)
    area = face_areas(vertices, faces)
    total = area.sum()
    s = t.sum(1)
    mean = (area[:, None] * s).sum(0) / (3 * total)
    second = np.einsum("f,fi,fj->ij", area, s, s) + np.einsum("f,fki,fkj->ij", area, t, t)
    cov = second / (12 * total) - np.outer(mean, mean)
    return mean, 0.5 * (cov + cov.T)


def pca_axes(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal directions of a covariance as the columns of a right-handed rotation, largest
    variance first, and the variances."""
    vals, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    vals, R = vals[::-1].copy(), vecs[:, ::-1].copy()
    return _canonical_signs(R), vals


def _canonical_signs(R: np.ndarray) -> np.ndarray:
    """A fixed sign per axis (largest component positive), then right-handed: reproducible fits."""
    R = R.copy()
    for k in range(3):
        if R[np.argmax(np.abs(R[:, k])), k] < 0:
            R[:, k] = -R[:, k]
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    return R


def resolve_ambiguous_axes(R: np.ndarray, variances: np.ndarray, points: np.ndarray, ratio: float) -> np.ndarray:
    """Where principal variances are nearly equal (a square plate, a cylinder, a cube) PCA's axes
    are arbitrary. Two alike: turn the two axes in their plane to the smallest bounding rectangle
    of ``points`` (0.5 degree steps). All three alike: the minimum-volume box of ``points``
    (trimesh's ``oriented_bounds``). So a square seat gets a square box, not a 45-degree one."""
    if not variances[0] > 0:
        return R
    if variances[2] / variances[0] >= ratio:
        import trimesh

        to_origin, extents = trimesh.bounds.oriented_bounds(points)
        Rb = to_origin[:3, :3].T[:, np.argsort(-np.asarray(extents), kind="stable")]
        return _canonical_signs(Rb)
    R = R.copy()
    angles = np.deg2rad(np.arange(0.0, 90.0, 0.5))
    for a, b in ((0, 1), (1, 2)):
        if variances[b] / variances[a] < ratio:
            continue
        u, w = points @ R[:, a], points @ R[:, b]
        cu, sw = np.cos(angles)[:, None], np.sin(angles)[:, None]
        pu, pw = cu * u + sw * w, -sw * u + cu * w  # (angles, P)
        area = (pu.max(1) - pu.min(1)) * (pw.max(1) - pw.min(1))
        t = angles[int(np.argmin(area))]
        ra, rb = R[:, a].copy(), R[:, b].copy()
        R[:, a], R[:, b] = np.cos(t) * ra + np.sin(t) * rb, -np.sin(t) * ra + np.cos(t) * rb
    return R


def box_from_axes(R: np.ndarray, extent_points: np.ndarray, min_half: float) -> np.ndarray:
    """Tightest box with axes ``R`` (columns) around ``extent_points``, as 12 cuboid parameters."""
    q = extent_points @ R  # local coordinates along each axis
    lo, hi = q.min(0), q.max(0)
    c = R @ (0.5 * (lo + hi))
    half = np.maximum(0.5 * (hi - lo), min_half)
    return np.concatenate([c, half, R[:, 0], R[:, 1]])


def fit_pca_cuboid(
    vertices: np.ndarray, faces: np.ndarray, min_half: float = 0.005, ambiguity_ratio: float = 0.9
) -> np.ndarray:
    """One PCA box ``(12,)`` around a part given as a triangle mesh (see the module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    corners = v[np.unique(f)] if len(f) else v
    if len(f) and face_areas(v, f).sum() > 0:
        mean, cov = surface_moments(v, f)
    else:  # no area (a part of degenerate faces): fall back to its vertices
        mean = corners.mean(0)
        cov = (corners - mean).T @ (corners - mean) / len(corners)
    R, var = pca_axes(cov)
    R = resolve_ambiguous_axes(R, var, corners - mean, ambiguity_ratio)
    return box_from_axes(R, corners, min_half)


def keep_largest(params: np.ndarray, k: int, volumes: np.ndarray | None = None) -> np.ndarray:
    """The ``k`` handles of largest volume, in decreasing volume order (stable for ties).

    ``volumes (K,)`` defaults to the boxes' ``prod(l)`` (the order is the same as for ``8 prod(l)``);
    other handle types pass their own.
    """
    vol = np.prod(params[:, 3:6], axis=1) if volumes is None else np.asarray(volumes)
    order = np.argsort(-vol, kind="stable")
    return params[order[:k]]


def part_faces(faces: np.ndarray, labels: np.ndarray) -> list[np.ndarray]:
    """The faces of each part of a per-face segmentation ``labels (F,)``, in sorted label order."""
    labels = np.asarray(labels).reshape(-1)
    if len(labels) != len(faces):
        raise ShapeHandlesError(f"segmentation has {len(labels)} labels but the mesh has {len(faces)} faces")
    return [faces[labels == lab] for lab in np.unique(labels)]


def fit_part_cuboids(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, config: CuboidFitConfig = CuboidFitConfig()
) -> tuple[HandleSet, int]:
    """One PCA box per label of a per-face segmentation; returns (the kept boxes, the number of parts).

    ``labels (F,)`` assigns a part id to every face. Boxes are in the mesh's coordinates.
    """
    parts = part_faces(faces, labels)
    rows = [fit_pca_cuboid(vertices, f, config.min_half_extent, config.ambiguity_ratio) for f in parts]
    params = keep_largest(np.asarray(rows).reshape(-1, 12), config.max_cuboids)
    return HandleSet("cuboid", params, meta={"method": "pca", "parts": int(len(parts))}), int(len(parts))


def read_seg(path: str | os.PathLike, num_faces: int | None = None, face_map: FaceMap | None = None) -> np.ndarray:
    """Read a per-face label file (PSB ``.seg``: one integer per line, line i = face i).

    ``num_faces`` is the mesh's triangle count. For a file with polygons (``face_map``) the labels
    may be one per polygon of the file (they are carried onto its triangles) or one per triangle.
    """
    p = Path(path)
    if not p.is_file():
        raise ShapeHandlesError(f"segmentation file not found: {p}")
    try:
        tokens = p.read_text(encoding="utf-8", errors="strict").split()
        labels = np.array([int(t) for t in tokens], dtype=np.int64)
    except (UnicodeDecodeError, ValueError):
        raise ShapeHandlesError(f"{p}: not a per-face label file (expected one integer per line)") from None
    if len(labels) == 0:
        raise ShapeHandlesError(f"{p}: the segmentation is empty")
    if face_map is not None and len(labels) == face_map.count:
        return face_map.expand(labels)
    if num_faces is not None and len(labels) != num_faces:
        if face_map is not None:
            raise ShapeHandlesError(f"{p}: {len(labels)} labels for a mesh with {face_map.count} faces "
                                    f"({num_faces} triangles): give one label per face or per triangle")
        raise ShapeHandlesError(f"{p}: {len(labels)} labels for a mesh with {num_faces} faces")
    return labels
