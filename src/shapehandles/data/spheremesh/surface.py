"""The surface of a sphere-mesh: meshing, sampling, signed distance and distances to a mesh.

Meshing uses the Gauss map instead of a convex-hull call per handle. For a unit direction ``u``
the point of a sphere-triangle's hull (the convex hull of its three balls) with outward normal
``u`` is the support point ``c_i + r_i u`` of the ball maximising ``u . c_i + r_i``. Mapping every
vertex of an icosphere that way, and keeping the icosphere's triangles, gives a closed polyhedron
inscribed in the hull: the balls' caps come out as icosphere patches, and the flat triangle and
the round-cone strips as the triangles whose corners land on different balls. All handles are
meshed at once with a few array operations.

The union's boundary is sampled by area-weighting these meshes and dropping samples that lie
inside another handle (exact signed distance, numba port of
:func:`shapehandles.kernels.sphere_triangle.signed_distance`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shapehandles.icosphere import icosphere
from shapehandles.threads import map_rows, threads_for


SKELETON_SAMPLES = 32


def split_params(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, 12) -> radii (K, 3), centres (K, 3, 3)``."""
    p = np.asarray(params, dtype=np.float64).reshape(-1, 12)
    return p[:, 0:3], p[:, 3:12].reshape(-1, 3, 3)


def hull_meshes(params: np.ndarray, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangle meshes of all sphere-triangle handles ``(K, 12)``.

    Returns ``vertices (K * U, 3)``, outward ``faces (K * T, 3)`` and the handle of each face ``(K * T,)``.
    """
    U, T = icosphere(subdivisions)
    r, c = split_params(params)
    r = np.maximum(r, 0.0)
    k = len(r)
    score = np.einsum("ud,kid->kui", U, c) + r[:, None, :]  # (K, U, 3)
    best = np.argmax(score, axis=2)  # (K, U)
    kk = np.arange(k)[:, None]
    verts = c[kk, best] + r[kk, best][..., None] * U[None]
    faces = (T[None] + (np.arange(k) * len(U))[:, None, None]).reshape(-1, 3)
    owner = np.repeat(np.arange(k), len(T))
    return verts.reshape(-1, 3), faces, owner


@njit(cache=True, nogil=True)
def _edge_value(px, py, pz, c, h, i, j, ri, rj) -> float:
    """Signed distance to the round cone hull of balls ``i`` and ``j`` of handle ``h`` of ``c (K, 3, 3)``
    (scalar code: no temporaries, no views)."""
    dx, dy, dz = c[h, j, 0] - c[h, i, 0], c[h, j, 1] - c[h, i, 1], c[h, j, 2] - c[h, i, 2]
    qx, qy, qz = px - c[h, i, 0], py - c[h, i, 1], pz - c[h, i, 2]
    L = np.sqrt(dx * dx + dy * dy + dz * dz)
    t = 1.0 if rj > ri else 0.0
    if L > 1e-10:
        a = (qx * dx + qy * dy + qz * dz) / L
        perp = np.sqrt(max(qx * qx + qy * qy + qz * qz - a * a, 0.0))
        k = (rj - ri) / L
        if abs(k) < 1.0 - 1e-9:
            t = min(max((a + k * perp / np.sqrt(1.0 - k * k)) / L, 0.0), 1.0)
    ex, ey, ez = qx - t * dx, qy - t * dy, qz - t * dz
    return np.sqrt(ex * ex + ey * ey + ez * ez) - (ri + t * (rj - ri))


@njit(cache=True, nogil=True)
def hull_sdf(p: np.ndarray, r: np.ndarray, c: np.ndarray) -> float:
    """Signed distance from ``p`` to the hull of balls ``(c[i], r[i])``: exact outside, negative inside.

    The three round-cone edges, and the tangent plane facing ``p`` when its foot point falls inside
    the triangle (same construction as the torch kernel).
    """
    return _hull_sdf_at(p[0], p[1], p[2], r.reshape(1, 3), c.reshape(1, 3, 3), 0)


@njit(cache=True, nogil=True, inline="always")
def _hull_sdf_at(px, py, pz, R, C, h) -> float:
    """:func:`hull_sdf` of handle ``h`` of ``R (K, 3)``, ``C (K, 3, 3)``, reading them in place: the
    loops over points and handles make no views (each would cost two atomic reference counts)."""
    r0, r1, r2 = R[h, 0], R[h, 1], R[h, 2]
    best = min(
        _edge_value(px, py, pz, C, h, 0, 1, r0, r1),
        min(_edge_value(px, py, pz, C, h, 1, 2, r1, r2), _edge_value(px, py, pz, C, h, 0, 2, r0, r2)),
    )
    e1x, e1y, e1z = C[h, 1, 0] - C[h, 0, 0], C[h, 1, 1] - C[h, 0, 1], C[h, 1, 2] - C[h, 0, 2]
    e2x, e2y, e2z = C[h, 2, 0] - C[h, 0, 0], C[h, 2, 1] - C[h, 0, 1], C[h, 2, 2] - C[h, 0, 2]
    dr1 = r1 - r0
    dr2 = r2 - r0
    g11 = e1x * e1x + e1y * e1y + e1z * e1z
    g12 = e1x * e2x + e1y * e2y + e1z * e2z
    g22 = e2x * e2x + e2y * e2y + e2z * e2z
    det = g11 * g22 - g12 * g12
    if not det > 1e-9 * max(g11 * g22, 1e-10):
        return best
    alpha = (g22 * (-dr1) - g12 * (-dr2)) / det
    beta = (g11 * (-dr2) - g12 * (-dr1)) / det
    mx, my, mz = alpha * e1x + beta * e2x, alpha * e1y + beta * e2y, alpha * e1z + beta * e2z
    m2 = mx * mx + my * my + mz * mz
    if not m2 < 1.0 - 1e-9:
        return best
    nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    rx, ry, rz = px - C[h, 0, 0], py - C[h, 0, 1], pz - C[h, 0, 2]
    s0 = rx * nx + ry * ny + rz * nz
    gamma = np.sqrt(1.0 - m2) * (1.0 if s0 >= 0 else -1.0)
    tx, ty, tz = mx + gamma * nx, my + gamma * ny, mz + gamma * nz
    sc = s0 / gamma
    wx, wy, wz = rx - sc * tx, ry - sc * ty, rz - sc * tz
    w1 = wx * e1x + wy * e1y + wz * e1z
    w2 = wx * e2x + wy * e2y + wz * e2z
    l2 = (g22 * w1 - g12 * w2) / det
    l3 = (g11 * w2 - g12 * w1) / det
    l1 = 1.0 - l2 - l3
    if l1 < -1e-9 or l2 < -1e-9 or l3 < -1e-9:
        return best
    l1, l2, l3 = max(l1, 0.0), max(l2, 0.0), max(l3, 0.0)
    fx = px - (l1 * C[h, 0, 0] + l2 * C[h, 1, 0] + l3 * C[h, 2, 0])
    fy = py - (l1 * C[h, 0, 1] + l2 * C[h, 1, 1] + l3 * C[h, 2, 1])
    fz = pz - (l1 * C[h, 0, 2] + l2 * C[h, 1, 2] + l3 * C[h, 2, 2])
    face = np.sqrt(fx * fx + fy * fy + fz * fz) - (l1 * r0 + l2 * r1 + l3 * r2)
    return min(best, face)


@njit(cache=True, nogil=True)
def _union_sdf(points, r, c, centre, reach, skip):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        for k in range(r.shape[0]):
            if k == skip[i]:
                continue
            dx, dy, dz = px - centre[k, 0], py - centre[k, 1], pz - centre[k, 2]
            lower = np.sqrt(dx * dx + dy * dy + dz * dz) - reach[k]  # bounding-sphere lower bound
            if lower >= best:
                continue
            best = min(best, _hull_sdf_at(px, py, pz, r, c, k))
        out[i] = best
    return out


@njit(cache=True)
def _hidden(points, r, c, lo, hi, skip, tol):
    """True where a point lies deeper than ``tol[skip[i]]`` inside some handle other than ``skip[i]``.

    ``lo``/``hi`` are the handles' bounding boxes: a point outside a box shrunk by the tolerance
    cannot be that deep inside, which rules out most handles with six comparisons.
    """
    out = np.zeros(points.shape[0], np.bool_)
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        t = tol[skip[i]]
        for k in range(r.shape[0]):
            if k == skip[i]:
                continue
            if (
                px <= lo[k, 0] + t or px >= hi[k, 0] - t
                or py <= lo[k, 1] + t or py >= hi[k, 1] - t
                or pz <= lo[k, 2] + t or pz >= hi[k, 2] - t
            ):
                continue
            if _hull_sdf_at(px, py, pz, r, c, k) < -t:
                out[i] = True
                break
    return out


def _bounding(r: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = c.mean(axis=1)
    reach = (np.linalg.norm(c - centre[:, None], axis=2) + r).max(axis=1)
    return centre, reach


def union_sdf(points: np.ndarray, params: np.ndarray, skip: np.ndarray | None = None) -> np.ndarray:
    """Signed distance to the union of handles ``(K, 12)`` (exact outside; ``skip[i]`` ignores one handle)."""
    r, c = split_params(params)
    r = np.maximum(r, 0.0)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if skip is None:
        skip = np.full(len(pts), -1, np.int64)
    if len(r) == 0:
        return np.full(len(pts), np.inf)
    centre, reach = _bounding(r, c)
    r, c, skip = np.ascontiguousarray(r), np.ascontiguousarray(c), skip.astype(np.int64)
    return np.concatenate(map_rows(lambda s: _union_sdf(pts[s], r, c, centre, reach, skip[s]), len(pts)))


def sample_sphere_mesh(params: np.ndarray, n: int, seed: int = 0, subdivisions: int = 2) -> np.ndarray:
    """``n`` (rarely fewer) area-weighted points on the boundary of the union of the handles.

    Handles without area (radius 0: a bare segment or flat triangle) add ``SKELETON_SAMPLES``
    points each on their skeleton, so that degenerate parts still count as geometry.

    Overlapping handles hide most of each other's surface, so sampling every hull and rejecting
    hidden points wastes most of the work. Instead the hull-mesh vertices are tested once: only
    triangles with a visible corner are sampled, and only samples of partly visible triangles are
    tested exactly. Tolerance: the meshes are inscribed in the balls (icosphere chord error below
    1 % of the radius), so a point is hidden only when deeper than that inside another handle.
    """
    rng = np.random.default_rng(seed)
    v, f, owner = hull_meshes(params, subdivisions)
    if len(f) == 0 or n <= 0:
        return np.zeros((0, 3))
    r, c = split_params(params)
    r = np.ascontiguousarray(np.maximum(r, 0.0))
    c = np.ascontiguousarray(c)
    lo = np.ascontiguousarray((c - r[..., None]).min(axis=1))
    hi = np.ascontiguousarray((c + r[..., None]).max(axis=1))
    tol = 0.01 * r.max(axis=1) + 1e-9

    def hidden(pts: np.ndarray, own: np.ndarray) -> np.ndarray:
        return _hidden(np.ascontiguousarray(pts), r, c, lo, hi, own.astype(np.int64), tol)

    v_vis = ~hidden(v, np.repeat(np.arange(len(r)), len(v) // len(r)))
    n_vis = v_vis[f].sum(axis=1)
    cand = np.flatnonzero(n_vis > 0)
    if len(cand) == 0:
        return np.zeros((0, 3))
    def draw(count: int) -> np.ndarray:
        pts, face = _sample_with_faces(v, f[cand], count, rng)
        face = cand[face]
        partial = n_vis[face] < 3
        keep = np.ones(len(pts), bool)
        if partial.any():
            keep[partial] = ~hidden(pts[partial], owner[face[partial]])
        return pts[keep]

    out = draw(n)
    if 0 < len(out) < n:  # top up once for the hidden part of partly visible triangles
        out = np.concatenate([out, draw(int(np.ceil((n - len(out)) * n / len(out))))])
    out = out[:n]
    # zero-radius handles (a bare segment or flat triangle) have no area and would get no samples
    tri = v[f]
    area = np.bincount(owner, 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1), len(r))
    extent = np.linalg.norm(hi - lo, axis=1)
    thin = np.flatnonzero(area <= 1e-4 * np.maximum(extent, 1e-12) ** 2)
    if len(thin):
        per = SKELETON_SAMPLES
        lam = rng.dirichlet(np.ones(3), size=(len(thin), per))
        u = rng.normal(size=(len(thin), per, 3))
        u /= np.linalg.norm(u, axis=2, keepdims=True)
        pts = np.einsum("kpi,kid->kpd", lam, c[thin]) + np.einsum("kpi,ki->kp", lam, r[thin])[..., None] * u
        own = np.repeat(thin, per)
        pts = pts.reshape(-1, 3)
        out = np.concatenate([out, pts[~hidden(pts, own)]])
    return out


def _sample_with_faces(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator):
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    cdf = np.cumsum(area if total > 0 else np.ones(len(f)))
    idx = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(f) - 1)
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[idx]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0]), idx


@njit(cache=True)
def _nearest(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Exact distance from each of a few ``points`` to its nearest ``target`` (brute force)."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        best = np.inf
        for j in range(targets.shape[0]):
            d = (points[i, 0] - targets[j, 0]) ** 2 + (points[i, 1] - targets[j, 1]) ** 2 + (points[i, 2] - targets[j, 2]) ** 2
            best = min(best, d)
        out[i] = np.sqrt(best)
    return out


def _sample_tree(points: np.ndarray):
    """A k-d tree of a sphere-mesh's samples, built once and queried once: an unbalanced tree
    builds in about half the time and answers the same exact nearest distances."""
    from scipy.spatial import cKDTree

    return cKDTree(points, balanced_tree=False, compact_nodes=False)


WITNESSES = 64  # mesh samples farthest from a rejected sphere-mesh, tried first on the next one


class SurfaceDistance:
    """Two-sided distances between fixed mesh samples and a sphere-mesh's surface samples."""

    def __init__(self, mesh_points: np.ndarray):
        from scipy.spatial import cKDTree

        self.points = np.asarray(mesh_points, dtype=np.float64)
        self.tree = cKDTree(self.points)
        self.witnesses = np.zeros(0, np.int64)

    def __call__(self, params: np.ndarray, n: int, seed: int = 0) -> tuple[float, float]:
        """``(hausdorff, mean)``: the max and the average of the two one-sided mean distances."""
        sm = sample_sphere_mesh(params, n, seed)
        if len(sm) == 0:
            return float("inf"), float("inf")
        d_sm = self.tree.query(sm, workers=threads_for())[0]
        d_mesh = _sample_tree(sm).query(self.points, workers=threads_for())[0]
        return float(max(d_sm.max(), d_mesh.max())), float(0.5 * (d_sm.mean() + d_mesh.mean()))

    def below(self, params: np.ndarray, n: int, seed: int, bound: float) -> tuple[float, float | None]:
        """``__call__``'s ``(hausdorff, mean)``, or ``(lower bound >= bound, None)`` once a miss is certain.

        Every sample of the sphere-mesh lies inside the union of its handles (the hull meshes are
        inscribed), so a mesh sample outside the union by ``d`` is at least ``d`` from every sample:
        a miss is certain, before any sampling, when the union's signed distance reaches ``bound``.
        That is tried first on the previous miss's farthest mesh samples (the witnesses), then on
        all of them; after sampling, the witnesses against the samples (brute force), then the
        samples against the mesh's tree with ``bound`` as cut-off. Only a sphere-mesh that passes
        all of these pays for a k-d tree of its own samples, and then gets exactly ``__call__``'s
        values (same samples, same queries).
        """
        margin = bound * (1.0 + 1e-9)  # for the rounding of the signed distance
        if len(self.witnesses):
            outside = union_sdf(self.points[self.witnesses], params).max()
            if outside >= margin:
                return float(outside), None
        sdf = union_sdf(self.points, params)
        if sdf.max() >= margin:
            self.witnesses = np.argsort(sdf, kind="stable")[-WITNESSES:]
            return float(sdf.max()), None
        sm = sample_sphere_mesh(params, n, seed)
        if len(sm) == 0:
            return float("inf"), float("inf")
        if len(self.witnesses):
            d = _nearest(self.points[self.witnesses], sm)
            if d.max() >= bound:
                return float(d.max()), None
        d_sm = self.tree.query(sm, distance_upper_bound=bound, workers=threads_for())[0]  # inf beyond the cut-off
        if d_sm.max() >= bound:
            return float(max(bound, d_sm[np.isfinite(d_sm)].max(initial=0.0))), None
        d_mesh = _sample_tree(sm).query(self.points, workers=threads_for())[0]
        h = float(max(d_sm.max(), d_mesh.max()))
        if h >= bound:
            self.witnesses = np.argsort(d_mesh, kind="stable")[-WITNESSES:]
        return h, float(0.5 * (d_sm.mean() + d_mesh.mean()))
