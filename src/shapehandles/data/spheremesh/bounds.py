"""Radius bounds ``R_max`` that stop spheres from growing through thin parts.

Two rules, each a per-node quantity that merges cheaply when two nodes collapse:

* ``thickness`` (our default): every face casts three rays from its centroid around
  its inward normal; they bound the largest ball that fits under that face (the shape-diameter
  idea, see :func:`vertex_thickness`). A vertex takes the median over its faces (robust to rays
  that graze an edge), and a node the *minimum* over the vertices it absorbed: a sphere never gets wider than
  the thinnest part of the surface it stands for, which is exactly what stops a sphere fitted to
  one side of a seat or a wing from bulging through the other side. Where no ray hits (open or
  inconsistently oriented parts) a node falls back to the ``width`` rule.
* ``width`` (the public C++ reference's rule): each node keeps the min/max projection of its
  polygon fan on 3 axes plus 30 Fibonacci directions, merged elementwise; ``R_max`` is the smallest
  width. It stops spheres exploding on flat regions but not growing through thin walls once both
  sides of a wall belong to the node's fan-extent.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MODES = {"none": 0, "width": 1, "thickness": 2, "both": 3}


def width_directions(n_fib: int = 30) -> np.ndarray:
    """The 3 axes plus ``n_fib`` Fibonacci directions on the upper hemisphere, ``(3 + n_fib, 3)``."""
    i = np.arange(n_fib) + 0.5
    z = i / n_fib  # uniform in (0, 1]: a hemisphere is enough, widths are symmetric
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    rho = np.sqrt(1.0 - z * z)
    fib = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    return np.concatenate([np.eye(3), fib])


@njit(cache=True)
def fan_extents(proj: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex min / max of the projections of its one-ring fan, ``(V, D)`` each."""
    nv, nd = proj.shape
    lo = proj.copy()
    hi = proj.copy()
    for f in range(faces.shape[0]):
        for a in range(3):
            v = faces[f, a]
            for b in range(3):
                u = faces[f, b]
                for d in range(nd):
                    x = proj[u, d]
                    if x < lo[v, d]:
                        lo[v, d] = x
                    if x > hi[v, d]:
                        hi[v, d] = x
    return lo, hi


CONE_DEG = 45.0  # tilt of the two side rays from the inward normal


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(n, e1)


def vertex_thickness(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Per-vertex inscribed-ball radius estimate ``(V,)``.

    Each face casts three rays from its centroid: along the inward normal and tilted by
    ``CONE_DEG`` towards two orthogonal tangent directions. A ray at angle ``theta`` that leaves
    the solid after ``t`` bounds the ball tangent at the centroid (centre on the inward normal) by
    ``t / (2 cos theta)``; the face keeps the smallest bound. The tilted rays catch slab rims,
    whose normal ray runs along the slab: one of the two climbs at least 30 degrees towards a face
    of the slab, so the bound is at most ~1.4 times the slab's half-thickness. A vertex takes the median over its faces. Rays that miss, or first meet a face turned
    against them (open or badly oriented parts), give no estimate; a vertex with none gets
    ``inf`` (the caller falls back to ``width``).
    """
    from shapehandles.data.spheremesh.rays import RayCaster

    best = np.full(len(faces), np.inf)
    if (areas > 0).any():
        tree = RayCaster(vertices, faces)
        leaves = tree.leaf_order  # rays cast in the tree's order follow each other's paths (cache)
        fidx = leaves[areas[leaves] > 0]
        scale = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
        n = normals[fidx]
        origin = np.ascontiguousarray(vertices[faces[fidx]].mean(axis=1) - 1e-7 * scale * n)
        e1, e2 = _tangent_basis(n)
        th = np.radians(CONE_DEG)
        dirs = [(-n, 1.0)] + [(-np.cos(th) * n + np.sin(th) * e, np.cos(th)) for e in (e1, e2)]
        face_best = np.full(len(fidx), np.inf)
        for d, cos in dirs:
            # only a hit nearer than the face's best bound so far can lower it
            hit, t = tree.first_hits(origin, d, tmax=face_best * (2.0 * cos))
            ok = (hit >= 0) & np.isfinite(t) & (t > 0)
            # a ray leaving the solid exits through a face turned its way
            ok &= np.einsum("ij,ij->i", normals[np.maximum(hit, 0)], d) > 0
            face_best = np.minimum(face_best, np.where(ok, t / (2.0 * cos), np.inf))
        best[fidx] = face_best
    return _vertex_median(faces, best, len(vertices))


@njit(cache=True)
def _vertex_median(faces: np.ndarray, half: np.ndarray, nv: int) -> np.ndarray:
    deg = np.zeros(nv + 1, np.int64)
    for f in range(faces.shape[0]):
        if np.isfinite(half[f]):
            for k in range(3):
                deg[faces[f, k] + 1] += 1
    start = np.cumsum(deg)
    vals = np.empty(start[-1])
    fill = start[:-1].copy()
    for f in range(faces.shape[0]):
        if np.isfinite(half[f]):
            for k in range(3):
                v = faces[f, k]
                vals[fill[v]] = half[f]
                fill[v] += 1
    out = np.full(nv, np.inf)
    for v in range(nv):
        if start[v + 1] > start[v]:
            out[v] = np.median(vals[start[v] : start[v + 1]])
    return out
