"""The unit icosphere, without trimesh: importing trimesh costs about 0.4 s of a 5 s ``parse --refine``.

It is trimesh's ``creation.icosphere`` bit for bit (its icosahedron, its edge order, its
re-projection onto the sphere after each subdivision), so sphere-triangle meshes and the seeded
samples drawn on them are the same as before; ``tests/test_icosphere.py`` checks it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

_A, _B = 0.5257311121191336, 0.85065080835204  # trimesh's stored icosahedron: (0, +-1, +-phi) / |.|
_VERTICES = (
    (-_A, _B, 0), (_A, _B, 0), (-_A, -_B, 0), (_A, -_B, 0), (0, -_A, _B), (0, _A, _B),
    (0, -_A, -_B), (0, _A, -_B), (_B, 0, -_A), (_B, 0, _A), (-_B, 0, -_A), (-_B, 0, _A),
)
_FACES = (
    (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
    (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
    (8, 6, 7), (9, 8, 1),
)


def _to_unit(v: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.dot(v**2, [1.0, 1.0, 1.0]))
    return v + (v / s[:, None]) * (1.0 - s)[:, None]


def _subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each face into four; one midpoint per edge, edges ordered by (larger, smaller) vertex index."""
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, first, inverse = np.unique(edges[:, 1] * (len(v) + 1) + edges[:, 0], return_index=True, return_inverse=True)
    m = inverse.reshape(-1, 3) + len(v)
    faces = np.column_stack(
        [f[:, 0], m[:, 0], m[:, 2], m[:, 0], f[:, 1], m[:, 1], m[:, 2], m[:, 1], f[:, 2], m[:, 0], m[:, 1], m[:, 2]]
    ).reshape(-1, 3)
    return np.vstack((v, v[edges[first]].mean(axis=1))), faces


@lru_cache(maxsize=8)
def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Read-only vertices ``(V, 3)`` float64 on the unit sphere and faces ``(F, 3)`` int64, outward."""
    v, f = np.array(_VERTICES, dtype=np.float64), np.array(_FACES, dtype=np.int64)
    for _ in range(subdivisions):
        v, f = _subdivide(v, f)
        v = _to_unit(v)
    if subdivisions <= 0:
        v = _to_unit(v)
    v.flags.writeable = False
    f.flags.writeable = False
    return v, f
