"""What the fit matches: the mesh's occupancy at labelled points, its surface, and a voxel grid.

Occupancy is the evaluator's (generalised winding number > 0.5,
:func:`shapehandles.eval.occupancy.mesh_occupancy`), so soups and meshes with small holes work.
The labelled points are half uniform in the mesh's padded bounding box, half near its surface
(where the union's boundary must be placed precisely). The voxel grid, for the initial
decomposition, marks the cells whose centre is inside *or* that hold a surface sample, so that
parts thinner than a cell (wings, chair slats) are not lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapehandles.data.meshes import sample_surface
from shapehandles.eval.occupancy import mesh_occupancy

_PAD = 0.05  # the uniform points' margin around the bounding box (canonical units)
_NEAR_SIGMA = 0.02  # the near-surface points' Gaussian offset from the surface
_N_SURFACE = 4_000  # surface samples for the surface term


@dataclass(frozen=True)
class Targets:
    """Labelled points, surface samples and the solid voxel grid of one canonical mesh."""

    points: np.ndarray  # (N, 3) float64: uniform in the padded box, then near the surface
    inside: np.ndarray  # (N,) bool: the mesh's occupancy at ``points``
    surface: np.ndarray  # (S, 3) float64: area-weighted samples on the mesh
    voxels: np.ndarray  # (nx, ny, nz) bool: cells inside or touching the surface
    origin: np.ndarray  # (3,) the centre of cell (0, 0, 0)
    step: float  # the cells' edge length

    def cell_centres(self, cells: np.ndarray) -> np.ndarray:
        """World centres ``(n, 3)`` of integer cells ``(n, 3)``."""
        return self.origin + cells * self.step


def make_targets(
    vertices: np.ndarray, faces: np.ndarray, resolution: int = 60, n_points: int = 40_000, seed: int = 0
) -> Targets:
    """Sample and label everything the fit needs from a canonical mesh (seeded)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    step = float((hi - lo).max()) / resolution
    counts = np.maximum(1, np.ceil((hi - lo) / step).astype(int))
    origin = 0.5 * (lo + hi) - 0.5 * (counts - 1) * step
    axes = [np.arange(n) for n in counts]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    shell = sample_surface(v, faces, 30 * resolution * resolution, seed).astype(np.float64)
    surface = sample_surface(v, faces, _N_SURFACE + n_points // 2, seed + 1).astype(np.float64)
    near = surface[_N_SURFACE:] + rng.normal(0.0, _NEAR_SIGMA, (n_points // 2, 3))
    uniform = rng.uniform(lo - _PAD, hi + _PAD, (n_points - len(near), 3))
    points = np.concatenate([uniform, near])
    occ = mesh_occupancy(v, faces, np.concatenate([points, origin + cells * step]))
    voxels = occ[len(points):].reshape(tuple(counts))
    hit = np.clip(np.rint((shell - origin) / step).astype(int), 0, counts - 1)
    voxels[hit[:, 0], hit[:, 1], hit[:, 2]] = True
    return Targets(points, occ[: len(points)], surface[:_N_SURFACE], voxels, origin, step)
