"""PCA cuboids from part segmentations (the paper's PartNet pipeline, Sec. 4.1).

For each part: the area-weighted covariance of its surface gives the centroid and the
principal directions (the axes, made right-handed). It is computed exactly per triangle -
the limit of infinitely many area-weighted surface samples, so neither tessellation (as
with raw vertices) nor sampling noise tilts the axes; the part's vertices projected on those axes give the
extents, so the box contains the whole part. Then the largest boxes by volume are kept
(the paper keeps at most 30). Parameters follow the core: ``c, l`` (half-extents), ``r1, r2``
with ``R``'s columns the box axes.

Coarse segmentations (COSEG's one label for four legs and their stretchers) make boxes that are
mostly empty. ``split_ratio`` splits such a part into pieces first (:func:`split_part`), much as
PartNet's finer leaf parts would; off by default, as in the paper.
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
    split_ratio: float = 0.0  # 0: one box per part (the paper); r in (0, 1): split parts whose pieces' boxes hold < r of its volume
    split_min_area: float = 0.03  # no piece of a split may have less than this share of its part's area
    split_depth: int = 4  # at most 2**depth pieces per part

    def check(self) -> None:
        if not 0.0 <= self.split_ratio < 1.0:
            raise ShapeHandlesError(f"--split-parts must be in [0, 1) (0: one box per part), got {self.split_ratio}")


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


def split_components(faces: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One part per connected component (through shared vertices) of each label's faces.

    Returns ``(part (F,) numbered 0.. in order of first face, label of each part)``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, np.int64)
    n_f, n_v = len(faces), int(faces.max()) + 1
    _, code = np.unique(labels, return_inverse=True)
    # nodes: faces, then one copy of every vertex per label, so only same-label faces meet
    vnode = n_f + code[:, None] * n_v + faces
    rows = np.repeat(np.arange(n_f), 3)
    graph = coo_matrix((np.ones(3 * n_f), (rows, vnode.reshape(-1))), shape=(n_f + n_v * (code.max() + 1),) * 2)
    _, comp = connected_components(graph, directed=False)
    _, first, part = np.unique(comp[:n_f], return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first, kind="stable"), kind="stable")
    part = order[part]
    part_label = np.empty(len(first), np.asarray(labels).dtype)
    part_label[part] = labels
    return part, part_label


def _volume(box: np.ndarray) -> float:
    return float(np.prod(box[3:6]))


def _best_cut(vertices: np.ndarray, faces: np.ndarray, box: np.ndarray, config: CuboidFitConfig):
    """The cut of ``faces`` into connected pieces with the least total box volume: a plane across one
    of ``box``'s axes at a decile of the face centroids, each side split into its connected pieces;
    ``(volume, pieces, their boxes)``, or ``None`` when every cut leaves one piece or a piece too small."""
    axes = np.stack([box[6:9], box[9:12], np.cross(box[6:9], box[9:12])], 1)
    centroids = vertices[faces].mean(1)
    min_area = config.split_min_area * face_areas(vertices, faces).sum()
    best = None
    for k in range(3):
        along = centroids @ axes[:, k]
        for t in np.quantile(along, np.linspace(0.1, 0.9, 9)):
            pieces = []
            for side in (faces[along < t], faces[along >= t]):
                if len(side):
                    comp, _ = split_components(side, np.zeros(len(side), np.int64))
                    pieces += [side[comp == c] for c in range(comp.max() + 1)]
            if len(pieces) < 2 or min(face_areas(vertices, p).sum() for p in pieces) < min_area:
                continue
            boxes = [fit_pca_cuboid(vertices, p, config.min_half_extent, config.ambiguity_ratio) for p in pieces]
            volume = sum(_volume(b) for b in boxes)
            if best is None or volume < best[0]:
                best = (volume, pieces, boxes)
    return best


def split_part(
    vertices: np.ndarray, faces: np.ndarray, config: CuboidFitConfig, depth: int = 0, box: np.ndarray | None = None
) -> list[np.ndarray]:
    """The faces of one part as pieces that boxes fit well: the part as it is, unless the best cut
    (:func:`_best_cut`) gives pieces whose boxes hold less than ``config.split_ratio`` of the part's
    box volume; then each piece, split again the same way (to ``config.split_depth``). ``box`` is the
    part's PCA box when the caller has it already.

    Legs under a rail come apart into legs and rail; a box-like part stays whole (any cut of a box's
    surface gives pieces with about the box's volume). Cuts are greedy, one at a time: a part that
    only two cuts together would improve (an H of two legs and a crossbar) stays whole."""
    if config.split_ratio <= 0 or depth >= config.split_depth or len(faces) < 8:
        return [faces]
    if box is None:
        box = fit_pca_cuboid(vertices, faces, config.min_half_extent, config.ambiguity_ratio)
    best = _best_cut(vertices, faces, box, config)
    if best is None or best[0] >= config.split_ratio * _volume(box):
        return [faces]
    return [g for p, b in zip(best[1], best[2]) for g in split_part(vertices, p, config, depth + 1, b)]


def keep_largest(params: np.ndarray, k: int, volumes: np.ndarray | None = None) -> np.ndarray:
    """The ``k`` handles of largest volume, in decreasing volume order (stable for ties).

    ``volumes (K,)`` defaults to the boxes' ``prod(l)`` (the order is the same as for ``8 prod(l)``);
    other handle types pass their own.
    """
    vol = np.prod(params[:, 3:6], axis=1) if volumes is None else np.asarray(volumes)
    order = np.argsort(-vol, kind="stable")
    return params[order[:k]]


def part_faces(
    faces: np.ndarray, labels: np.ndarray, vertices: np.ndarray | None = None, config: CuboidFitConfig = CuboidFitConfig()
) -> list[np.ndarray]:
    """The faces of each part of a per-face segmentation ``labels (F,)``, in sorted label order;
    each split into pieces (:func:`split_part`) when ``config.split_ratio`` asks for it."""
    labels = np.asarray(labels).reshape(-1)
    if len(labels) != len(faces):
        raise ShapeHandlesError(f"segmentation has {len(labels)} labels but the mesh has {len(faces)} faces")
    parts = [faces[labels == lab] for lab in np.unique(labels)]
    if config.split_ratio > 0:
        v = np.asarray(vertices, np.float64)
        parts = [piece for f in parts for piece in split_part(v, f, config)]
    return parts


def fit_part_cuboids(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, config: CuboidFitConfig = CuboidFitConfig()
) -> tuple[HandleSet, int]:
    """One PCA box per label of a per-face segmentation (per piece of it, with ``config.split_ratio``);
    returns (the kept boxes, the number of parts or pieces).

    ``labels (F,)`` assigns a part id to every face. Boxes are in the mesh's coordinates.
    """
    config.check()
    parts = part_faces(faces, labels, vertices, config)
    rows = [fit_pca_cuboid(vertices, f, config.min_half_extent, config.ambiguity_ratio) for f in parts]
    params = keep_largest(np.asarray(rows).reshape(-1, 12), config.max_cuboids)
    meta = {"method": "pca", "parts": int(len(parts)), **({"split_ratio": config.split_ratio} if config.split_ratio else {})}
    return HandleSet("cuboid", params, meta=meta), int(len(parts))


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
