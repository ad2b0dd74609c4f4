"""First hits of many rays on one triangle mesh: a bounding-volume hierarchy in numba.

The thickness bound casts three rays per face. libigl's AABB tree did that in two threads (its
ray tests round to float32) and was the largest single cost of a PSB sphere-mesh; this one-thread
tree is 1.5-2x faster in wall time and about 3x in CPU. Build: split each node at the middle of
its centroids' longest extent (in half by count when that leaves one side empty), leaves of at
most ``LEAF`` triangles stored contiguously as ``(v0, e1, e2)``. Traversal: nearer child first,
a child is skipped once its box entry is past the best hit so far. Triangles are tested two-sided
(Moller-Trumbore in float64), so the hit is the first one at ``t > 0`` whatever the face's
orientation; the caller looks at the hit face's normal.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shapehandles.threads import map_rows

LEAF = 4
MIDPOINT_DEPTH = 48  # deeper nodes split in half by count, so the depth stays below 48 + log2(F)
STACK = 256  # build and traversal stacks: at most depth + 1 entries


@njit(cache=True)
def _build(lo: np.ndarray, hi: np.ndarray, cen: np.ndarray):
    """Nodes ``(box_lo, box_hi, left child (-1: leaf; right = left + 1), start, count)`` and the leaf ``order``."""
    n = cen.shape[0]
    order = np.arange(n)
    cap = max(2 * n, 1)
    blo = np.empty((cap, 3))
    bhi = np.empty((cap, 3))
    left = np.full(cap, -1, np.int64)
    start = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    depth = np.zeros(cap, np.int64)
    start[0], count[0] = 0, n
    nodes = 1
    stack = np.empty(STACK, np.int64)
    stack[0] = 0
    top = 1
    clo = np.empty(3)
    chi = np.empty(3)
    while top > 0:
        top -= 1
        node = stack[top]
        s, c = start[node], count[node]
        for d in range(3):
            blo[node, d] = np.inf
            bhi[node, d] = -np.inf
            clo[d] = np.inf
            chi[d] = -np.inf
        for j in range(s, s + c):
            t = order[j]
            for d in range(3):
                blo[node, d] = min(blo[node, d], lo[t, d])
                bhi[node, d] = max(bhi[node, d], hi[t, d])
                clo[d] = min(clo[d], cen[t, d])
                chi[d] = max(chi[d], cen[t, d])
        if c <= LEAF:
            continue
        axis = 0
        for d in range(1, 3):
            if chi[d] - clo[d] > chi[axis] - clo[axis]:
                axis = d
        k = 0
        if depth[node] < MIDPOINT_DEPTH:
            mid = 0.5 * (clo[axis] + chi[axis])
            i, j = s, s + c - 1
            while i <= j:  # partition the node's triangles around the middle
                if cen[order[i], axis] < mid:
                    i += 1
                else:
                    order[i], order[j] = order[j], order[i]
                    j -= 1
            k = i - s
        if k == 0 or k == c:  # deep (a lopsided tree) or all centroids equal: halve by count
            seg = order[s : s + c]
            keys = np.empty(c)
            for j in range(c):
                keys[j] = cen[seg[j], axis]
            seg[:] = seg[np.argsort(keys, kind="mergesort")]
            k = c // 2
        left[node] = nodes
        start[nodes], count[nodes] = s, k
        start[nodes + 1], count[nodes + 1] = s + k, c - k
        depth[nodes] = depth[nodes + 1] = depth[node] + 1
        stack[top] = nodes
        stack[top + 1] = nodes + 1
        top += 2
        nodes += 2
    return blo[:nodes].copy(), bhi[:nodes].copy(), left[:nodes].copy(), start[:nodes].copy(), count[:nodes].copy(), order


@njit(cache=True, inline="always")
def _box(blo, bhi, node, ox, oy, oz, ix, iy, iz, best) -> float:
    """Entry distance of the ray into ``node``'s box, ``inf`` when it misses it before ``best``."""
    a = (blo[node, 0] - ox) * ix
    b = (bhi[node, 0] - ox) * ix
    t0 = min(a, b)
    t1 = max(a, b)
    a = (blo[node, 1] - oy) * iy
    b = (bhi[node, 1] - oy) * iy
    t0 = max(t0, min(a, b))
    t1 = min(t1, max(a, b))
    a = (blo[node, 2] - oz) * iz
    b = (bhi[node, 2] - oz) * iz
    t0 = max(t0, min(a, b))
    t1 = min(t1, max(a, b))
    t0 = max(t0, 0.0)
    t1 = min(t1, best)
    return t0 if t0 <= t1 else np.inf


@njit(cache=True, nogil=True)
def _cast(tv0, te1, te2, blo, bhi, left, start, count, order, origins, dirs, tmax):
    n = origins.shape[0]
    hit = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    stack = np.empty(STACK, np.int64)
    entry = np.empty(STACK)
    for r in range(n):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        # a zero component: a huge finite inverse keeps the slab test free of 0 * inf
        ix = 1.0 / dx if dx != 0.0 else 1e300
        iy = 1.0 / dy if dy != 0.0 else 1e300
        iz = 1.0 / dz if dz != 0.0 else 1e300
        best = tmax[r]
        besti = -1
        top = 0
        t = _box(blo, bhi, 0, ox, oy, oz, ix, iy, iz, best)
        if t < best:
            stack[0] = 0
            entry[0] = t
            top = 1
        while top > 0:
            top -= 1
            if entry[top] >= best:
                continue
            node = stack[top]
            if left[node] < 0:
                for j in range(start[node], start[node] + count[node]):
                    e1x, e1y, e1z = te1[j, 0], te1[j, 1], te1[j, 2]
                    e2x, e2y, e2z = te2[j, 0], te2[j, 1], te2[j, 2]
                    px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
                    det = e1x * px + e1y * py + e1z * pz
                    if det == 0.0:
                        continue
                    inv = 1.0 / det
                    sx, sy, sz = ox - tv0[j, 0], oy - tv0[j, 1], oz - tv0[j, 2]
                    u = (sx * px + sy * py + sz * pz) * inv
                    if u < 0.0 or u > 1.0:
                        continue
                    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
                    w = (dx * qx + dy * qy + dz * qz) * inv
                    if w < 0.0 or u + w > 1.0:
                        continue
                    tt = (e2x * qx + e2y * qy + e2z * qz) * inv
                    if 0.0 < tt < best:
                        best, besti = tt, order[j]
                continue
            a = left[node]
            b = a + 1
            ta = _box(blo, bhi, a, ox, oy, oz, ix, iy, iz, best)
            tb = _box(blo, bhi, b, ox, oy, oz, ix, iy, iz, best)
            if tb < ta:
                a, b, ta, tb = b, a, tb, ta
            if tb < best:  # the farther child below the nearer one on the stack
                stack[top] = b
                entry[top] = tb
                top += 1
            if ta < best:
                stack[top] = a
                entry[top] = ta
                top += 1
        if besti >= 0:
            hit[r] = besti
            dist[r] = best
    return hit, dist


class RayCaster:
    """First hits of rays on a fixed triangle mesh (the tree is built once)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
        self.tree = _build(tri.min(axis=1), tri.max(axis=1), tri.mean(axis=1))
        t = tri[self.tree[-1]]
        self.v0 = np.ascontiguousarray(t[:, 0])
        self.e1 = np.ascontiguousarray(t[:, 1] - t[:, 0])
        self.e2 = np.ascontiguousarray(t[:, 2] - t[:, 0])

    def first_hits(
        self, origins: np.ndarray, dirs: np.ndarray, tmax: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(face (R,), t (R,))`` of each ray's first hit at ``0 < t < tmax`` (default ``inf``);
        ``-1`` and ``inf`` for a miss. A finite ``tmax`` prunes every box beyond it."""
        o = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(dirs, dtype=np.float64)
        lim = np.full(len(o), np.inf) if tmax is None else np.ascontiguousarray(np.broadcast_to(tmax, (len(o),)), dtype=np.float64)
        parts = map_rows(lambda s: _cast(self.v0, self.e1, self.e2, *self.tree, o[s], d[s], lim[s]), len(o))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    @property
    def leaf_order(self) -> np.ndarray:
        """The faces in the order the tree's leaves store them: nearby faces are next to each other."""
        return self.tree[-1]
