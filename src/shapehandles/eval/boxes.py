"""Axis-aligned boxes around handles and points sorted for box queries, torch-free.

What prunes the handle-union occupancy (:mod:`shapehandles.eval.occupancy`) and ``info``'s
volume (:mod:`shapehandles.summary`): each handle is only tested at the points in its box.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from shapehandles.kernels.rotation import rotation_6d_to_matrix


def _cuboid_bounds(params: np.ndarray) -> np.ndarray:
    R = rotation_6d_to_matrix(params[:, 6:9], params[:, 9:12])  # columns = box axes
    half = np.abs(R) @ params[:, 3:6, None]  # (K, 3, 1): world half-extent of each box
    c = params[:, 0:3]
    return np.stack([c - half[..., 0], c + half[..., 0]], axis=1)


def _sphere_triangle_bounds(params: np.ndarray) -> np.ndarray:
    r = np.maximum(params[:, 0:3], 0.0)[..., None]
    c = params[:, 3:12].reshape(-1, 3, 3)
    return np.stack([(c - r).min(axis=1), (c + r).max(axis=1)], axis=1)


# Axis-aligned bounds ``(K, D) -> (K, 2, 3)`` (lo, hi) that contain each handle's volume, by type
# name: exact for cuboids and sphere-triangles; a superquadric lies in its box (same first 12 params).
# A type without an entry is tested at every point (correct, only slower).
BOUNDS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "cuboid": _cuboid_bounds,
    "sphere_triangle": _sphere_triangle_bounds,
    "superquadric": _cuboid_bounds,
}

_PAD = 1e-9  # grow boxes a hair so that points on a handle's boundary are never pruned


class BoxIndex:
    """Points sorted by ``x`` so that the points in an axis-aligned box are found fast."""

    def __init__(self, points: np.ndarray):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.order = np.argsort(self.points[:, 0], kind="stable")
        self.sorted = self.points[self.order]
        self.xs = self.sorted[:, 0]

    def __len__(self) -> int:
        return len(self.points)

    def in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Indices (into the original order) of the points with ``lo <= p <= hi``."""
        a = np.searchsorted(self.xs, lo[0] - _PAD, side="left")
        b = np.searchsorted(self.xs, hi[0] + _PAD, side="right")
        s = self.sorted[a:b, 1:]
        m = (s[:, 0] >= lo[1] - _PAD) & (s[:, 0] <= hi[1] + _PAD) & (s[:, 1] >= lo[2] - _PAD) & (s[:, 1] <= hi[2] + _PAD)
        return self.order[a:b][m]
