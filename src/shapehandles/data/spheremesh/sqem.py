"""Spherical quadric error metric (SQEM, Thiery, Guy & Boubekeur 2013) and its constrained minimiser.

A sphere is ``s = (c, r)`` in R^4. The plane through ``p`` with unit outward normal ``n`` has the
quadric ``E(s) = (n . (c - p) + r)^2``: zero when the sphere touches the plane from the inside.
With ``n4 = (n, 1)`` and ``d = n . p`` that is ``E = s^T A s - 2 b^T s + c`` with
``A = n4 n4^T``, ``b = d n4``, ``c = d^2``. Quadrics add, and weighting scales all three parts.

The minimiser of a summed quadric subject to ``0 <= r <= r_max`` follows the order of the
authors' header (math re-derived): the full 4x4 system, else the two radius faces with a 3x3
centre system; when the system is singular (flat or cylindrical regions), the centre is restricted
to the segment between the two spheres being merged (a 2-variable box problem), and last the
segment's midpoint with the best radius. Every result is finite: no NaN reaches a priority queue.
"""

from __future__ import annotations

import numpy as np
from numba import njit

SINGULAR_EPS = 1e-9  # a Cholesky pivot below this times the largest diagonal entry = singular
NO_BOUND = 1e30  # r_max at or above this means "no upper radius face"


def face_planes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals ``(F, 3)`` (right-hand rule, outward for a positively oriented mesh) and areas ``(F,)``.

    Degenerate faces get a zero normal and zero area, so they add nothing to any quadric.
    """
    t = vertices[faces]
    cr = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    norm = np.linalg.norm(cr, axis=1)
    ok = norm > 0
    n = np.zeros_like(cr)
    n[ok] = cr[ok] / norm[ok, None]
    return n, 0.5 * norm


def plane_quadric(n: np.ndarray, p: np.ndarray, weight: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """The SQEM ``(A (4, 4), b (4,), c)`` of one plane through ``p`` with unit normal ``n``."""
    n4 = np.append(np.asarray(n, dtype=np.float64), 1.0)
    d = float(np.dot(n, p))
    return weight * np.outer(n4, n4), weight * d * n4, weight * d * d


def vertex_quadrics(
    vertices: np.ndarray, faces: np.ndarray, planes: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-vertex quadrics ``Q_v = sum over faces f containing v of (area_f / 3) Q(plane of f)``.

    ``planes`` is :func:`face_planes`'s result when the caller has it already. Returns
    ``A (V, 4, 4)``, ``b (V, 4)``, ``c (V,)``.
    """
    n, area = face_planes(vertices, faces) if planes is None else planes
    d = np.einsum("ij,ij->i", n, vertices[faces[:, 0]])
    A, b, c = _scatter_quadrics(np.ascontiguousarray(faces, dtype=np.int64), area / 3.0, n, d, len(vertices))
    return A.reshape(-1, 4, 4), b, c


@njit(cache=True)
def _scatter_quadrics(faces: np.ndarray, w: np.ndarray, n: np.ndarray, d: np.ndarray, nv: int):
    """Sum the weighted face quadrics into their corners, one corner slot at a time.

    Each slot is summed in face order into a zeroed buffer and then added, the same order of
    additions as one ``np.bincount`` per slot, so the quadrics do not depend on this loop.
    """
    A = np.zeros((nv, 16))
    b = np.zeros((nv, 4))
    c = np.zeros(nv)
    tA = np.empty((nv, 16))
    tb = np.empty((nv, 4))
    tc = np.empty(nv)
    n4 = np.empty(4)
    n4[3] = 1.0
    for k in range(3):
        tA[:] = 0.0
        tb[:] = 0.0
        tc[:] = 0.0
        for f in range(faces.shape[0]):
            v = faces[f, k]
            n4[0], n4[1], n4[2] = n[f, 0], n[f, 1], n[f, 2]
            wd = w[f] * d[f]
            for i in range(4):
                wi = w[f] * n4[i]
                for j in range(4):
                    tA[v, 4 * i + j] += wi * n4[j]
                tb[v, i] += wd * n4[i]
            tc[v] += wd * d[f]
        A += tA
        b += tb
        c += tc
    return A, b, c


@njit(cache=True, inline="always")
def evaluate(A: np.ndarray, b: np.ndarray, c: float, s: np.ndarray) -> float:
    """``E(s) = s^T A s - 2 b^T s + c``, clamped at 0 (it is a sum of squares; rounding can dip below)."""
    e = c
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += A[i, j] * s[j]
        e += s[i] * acc - 2.0 * b[i] * s[i]
    return e if e > 0.0 else 0.0


@njit(cache=True, inline="always")
def _cholesky_solve(M: np.ndarray, rhs: np.ndarray, k: int, out: np.ndarray, L: np.ndarray) -> bool:
    """Solve the leading ``k x k`` block of ``M x = rhs`` into ``out[:k]`` (``L`` is 4x4 scratch).

    Returns False when a pivot falls below ``SINGULAR_EPS`` times the largest diagonal entry.
    """
    scale = 0.0
    for i in range(k):
        scale = max(scale, abs(M[i, i]))
    if not scale > 0.0:
        return False
    for j in range(k):
        s = M[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > SINGULAR_EPS * scale:
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, k):
            t = M[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / L[j, j]
    for i in range(k):  # forward substitution into out
        t = rhs[i]
        for p in range(i):
            t -= L[i, p] * out[p]
        out[i] = t / L[i, i]
    for i in range(k - 1, -1, -1):  # back substitution
        t = out[i]
        for p in range(i + 1, k):
            t -= L[p, i] * out[p]
        out[i] = t / L[i, i]
    for i in range(k):
        if not np.isfinite(out[i]):
            return False
    return True


@njit(cache=True, inline="always")
def _seg_dist(x: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> float:
    """Distance from the centre ``x[:3]`` to the segment ``[pa, pb]``."""
    ll = 0.0
    dot = 0.0
    for i in range(3):
        d = pb[i] - pa[i]
        ll += d * d
        dot += (x[i] - pa[i]) * d
    t = min(max(dot / ll, 0.0), 1.0) if ll > 0.0 else 0.0
    q = 0.0
    for i in range(3):
        e = x[i] - (pa[i] + t * (pb[i] - pa[i]))
        q += e * e
    return np.sqrt(q)


@njit(cache=True, inline="always")
def _clamp1d(curv: float, grad: float, lo: float, hi: float) -> float:
    """Minimiser of ``curv t^2 + 2 grad t`` over ``[lo, hi]`` (``hi`` may be ``NO_BOUND``)."""
    if curv > 0.0:
        t = -grad / curv
    elif grad < 0.0:
        t = hi
    elif grad > 0.0:
        t = lo
    else:
        t = 0.5 * (lo + hi) if hi < NO_BOUND else lo
    return min(max(t, lo), hi)


@njit(cache=True, inline="always")
def _keep_better(A: np.ndarray, b: np.ndarray, c: float, cand: np.ndarray, out: np.ndarray, best: float) -> float:
    """The lower of ``best`` and ``cand``'s cost; ``cand`` is copied into ``out`` when it wins."""
    e = evaluate(A, b, c, cand)
    if e < best:
        out[:] = cand
        return e
    return best


@njit(cache=True)
def minimise_into(
    A: np.ndarray, b: np.ndarray, c: float, pa: np.ndarray, pb: np.ndarray, rmax: float, out: np.ndarray,
    L: np.ndarray, cand: np.ndarray, rhs: np.ndarray,
) -> tuple[float, int]:
    """Write the sphere minimising the quadric with ``0 <= r <= rmax`` into ``out (4,)``.

    Returns ``(cost, stage)``; stages: 0 full system, 1 a radius face of the box, 2 the segment
    ``[pa, pb]``, 3 its midpoint. ``L (4, 4)``, ``cand (4,)`` and ``rhs (4,)`` are scratch, separate
    arrays rather than views of one (every view costs two atomic reference-count updates, a
    tenth of the collapse loop's time when they were views). A solution whose centre lies
    farther from the segment than twice its radius plus the segment length (the mark of an
    ill-conditioned, near-flat system) is treated as singular.
    """
    seg_len = 0.0
    for i in range(3):
        seg_len += (pb[i] - pa[i]) ** 2
    seg_len = np.sqrt(seg_len)
    if _cholesky_solve(A, b, 4, out, L):
        if 0.0 <= out[3] <= rmax and _seg_dist(out, pa, pb) <= 2.0 * (out[3] + seg_len):
            return evaluate(A, b, c, out), 0
        best_cost = np.inf
        for face in range(2):
            r = 0.0 if face == 0 else rmax
            if r >= NO_BOUND:
                continue
            for i in range(3):
                rhs[i] = b[i] - r * A[i, 3]
            if _cholesky_solve(A, rhs, 3, cand, L):
                cand[3] = r
                if _seg_dist(cand, pa, pb) <= 2.0 * (r + seg_len):
                    best_cost = _keep_better(A, b, c, cand, out, best_cost)
        if best_cost < np.inf:
            return best_cost, 1
    # Segment: s = s0 + lam (seg, 0) + r e_r with s0 = (pa, 0); E = E0 + 2 g.x + x^T H x, x = (lam, r).
    h11 = 0.0
    h12 = 0.0
    g1 = 0.0
    for i in range(3):
        di = pb[i] - pa[i]
        adi = 0.0
        gi = -b[i]
        for j in range(3):
            adi += A[i, j] * (pb[j] - pa[j])
            gi += A[i, j] * pa[j]
        h11 += di * adi
        h12 += di * A[i, 3]
        g1 += di * gi
    h22 = A[3, 3]
    g2 = -b[3]
    for j in range(3):
        g2 += A[3, j] * pa[j]
    det = h11 * h22 - h12 * h12
    if h11 > 0.0 and h22 > 0.0 and det > SINGULAR_EPS * h11 * h22:
        best_cost = np.inf
        r_top = rmax if rmax < NO_BOUND else 0.0
        for k in range(5):
            if k == 0:  # interior optimum, if inside the box
                lk = (-g1 * h22 + g2 * h12) / det
                rk = (-g2 * h11 + g1 * h12) / det
                if not (0.0 <= lk <= 1.0 and 0.0 <= rk <= rmax):
                    continue
            elif k == 1:
                lk, rk = 0.0, _clamp1d(h22, g2, 0.0, rmax)
            elif k == 2:
                lk, rk = 1.0, _clamp1d(h22, g2 + h12, 0.0, rmax)
            elif k == 3:
                lk, rk = _clamp1d(h11, g1, 0.0, 1.0), 0.0
            else:
                lk, rk = _clamp1d(h11, g1 + h12 * r_top, 0.0, 1.0), r_top
            for i in range(3):
                cand[i] = pa[i] + lk * (pb[i] - pa[i])
            cand[3] = rk
            best_cost = _keep_better(A, b, c, cand, out, best_cost)
        if best_cost < np.inf:
            return best_cost, 2
    # Midpoint with the best radius (h22 = total weight > 0 unless every face was degenerate).
    for i in range(3):
        out[i] = 0.5 * (pa[i] + pb[i])
    r = _clamp1d(h22, g2 + 0.5 * h12, 0.0, rmax) if h22 > 0.0 else 0.0
    out[3] = r if np.isfinite(r) else 0.0
    e = evaluate(A, b, c, out)
    return (e if np.isfinite(e) else 0.0), 3


@njit(cache=True)
def minimise(A: np.ndarray, b: np.ndarray, c: float, pa: np.ndarray, pb: np.ndarray, rmax: float):
    """Allocating convenience form of :func:`minimise_into`: ``(sphere (4,), cost, stage)``."""
    out = np.zeros(4)
    cost, stage = minimise_into(A, b, c, pa, pb, rmax, out, np.zeros((4, 4)), np.zeros(4), np.zeros(4))
    return out, cost, stage
