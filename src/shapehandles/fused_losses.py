"""Fused CPU kernels (numba) for the paper's set losses, forward and backward.

:func:`field_terms` computes, from handle *parameters*, everything between the network and
the loss in a handful of compiled passes: the distance-field embeddings of generated and
target handles at the probes, the pairwise similarity ``D`` (eq. 2), precision ``P``
(eq. 3) and coverage ``C`` (eq. 4), plus the exact gradients. :func:`set_terms` does the
last step only, from a precomputed ``D`` (the L2 ablation, or handle types without a fused
field). In eager PyTorch the same computation is ~150 small ops (rotation, field, matmul,
sort, gather, cumprod, masked min) whose overhead is several milliseconds per batch.

The tensor implementations in :mod:`shapehandles.losses` and :mod:`shapehandles.kernels`
stay the reference, the training default and the path on GPUs (training opts in with
``--fused-loss``; docs/training.md says why it is not the default). ``tests/test_fused_losses.py``
checks these kernels against them, values and gradients, including masks, ties, degenerate
rotations and NaN inputs. Unlike the tensor path's ``|a|^2 + |b|^2 - 2 a.b``, ``D`` here is
``sum (a - b)^2``, exact down to 0.

Coverage sorts the generated handles by ``D`` for each target. With ``S_i = prod_{j<i}(1-e_j)``
in sorted order, ``C = sum_i d_i e_i S_i``, so ``dC/dd_i = e_i S_i`` and
``dC/de_i = S_i (d_i - T_i)`` with the suffix sums ``T_i = d_{i+1} e_{i+1} + (1 - e_{i+1}) T_{i+1}``
(``T_last = 0``): one pass each way, no division by ``1 - e``.
"""

from __future__ import annotations

import functools

import numba
import numpy as np
import torch

from shapehandles.handles import HandleType
from shapehandles.kernels import cuboid as _cuboid
from shapehandles.kernels import sphere_triangle as _st

# Reassociation lets LLVM vectorise the probe loops; no "no-NaN/no-inf" assumptions, so NaN
# inputs propagate as they do in the tensor path.
_FM = {"nsz", "contract", "reassoc", "arcp"}
_BIG = 1e6  # what the tensor path's masked min returns when a shape has no target handle
_LANES = 128  # coverage lanes (targets) per pass: key and index rows stay in L1


def _jit(fn):
    return numba.njit(cache=True, fastmath=_FM)(fn)


# --- the 6D rotation (Zhou et al. 2019), as in kernels.rotation ------------------------------


@numba.njit(cache=True, inline="always")
def _rotation(x1, y1, z1, x2, y2, z2):  # pragma: no cover - compiled
    """Gram-Schmidt columns ``b1, b2`` and what the backward needs, with the tensor path's fallbacks."""
    sq1 = x1 * x1 + y1 * y1 + z1 * z1
    n1 = np.sqrt(sq1) if sq1 > 1e-12 else 0.0
    ok1 = n1 > 1e-8
    if ok1:
        b1x, b1y, b1z = x1 / n1, y1 / n1, z1 / n1
    else:
        b1x, b1y, b1z = 1.0, 0.0, 0.0
    s = b1x * x2 + b1y * y2 + b1z * z2
    ux, uy, uz = x2 - s * b1x, y2 - s * b1y, z2 - s * b1z
    squ = ux * ux + uy * uy + uz * uz
    un = np.sqrt(squ) if squ > 1e-12 else 0.0
    sq2 = x2 * x2 + y2 * y2 + z2 * z2
    n2 = np.sqrt(sq2) if sq2 > 1e-12 else 0.0
    ok2 = un > 1e-6 * max(n2, 1e-8)
    # fallback for r2 parallel to r1: b1 x (x or y axis, whichever is less aligned with b1)
    if abs(b1x) < 0.9:
        ax, ay, az = 1.0, 0.0, 0.0
    else:
        ax, ay, az = 0.0, 1.0, 0.0
    wx, wy, wz = b1y * az - b1z * ay, b1z * ax - b1x * az, b1x * ay - b1y * ax
    wsq = wx * wx + wy * wy + wz * wz
    wn = max(np.sqrt(wsq) if wsq > 1e-12 else 0.0, 1e-8)
    if ok2:
        b2x, b2y, b2z = ux / un, uy / un, uz / un
    else:
        b2x, b2y, b2z = wx / wn, wy / wn, wz / wn
    return b1x, b1y, b1z, b2x, b2y, b2z, n1, ok1, s, un, ok2, ax, ay, az, wn


@numba.njit(cache=True)
def _rotations(params, R):  # pragma: no cover - compiled
    """``params (N, 12)`` cuboids -> ``R (N, 3, 3)`` with columns ``b1, b2, b3 = b1 x b2``."""
    for h in range(params.shape[0]):
        p = params[h]
        b1x, b1y, b1z, b2x, b2y, b2z = _rotation(p[6], p[7], p[8], p[9], p[10], p[11])[:6]
        R[h, 0, 0], R[h, 1, 0], R[h, 2, 0] = b1x, b1y, b1z
        R[h, 0, 1], R[h, 1, 1], R[h, 2, 1] = b2x, b2y, b2z
        R[h, 0, 2] = b1y * b2z - b1z * b2y
        R[h, 1, 2] = b1z * b2x - b1x * b2z
        R[h, 2, 2] = b1x * b2y - b1y * b2x


@numba.njit(cache=True, inline="always")
def _rotation_backward(p, g00, g01, g02, g10, g11, g12, g20, g21, g22, out):  # pragma: no cover
    """Chain ``dL/dR`` (``g_ik``; column ``k`` is ``b_k``) back to ``r1 = p[6:9]``, ``r2 = p[9:12]``."""
    x2, y2, z2 = p[9], p[10], p[11]
    b1x, b1y, b1z, b2x, b2y, b2z, n1, ok1, s, un, ok2, ax, ay, az, wn = _rotation(p[6], p[7], p[8], x2, y2, z2)
    # b3 = b1 x b2: d/db1 = b2 x g3, d/db2 = g3 x b1
    h1x = g00 + (b2y * g22 - b2z * g12)
    h1y = g10 + (b2z * g02 - b2x * g22)
    h1z = g20 + (b2x * g12 - b2y * g02)
    h2x = g01 + (g12 * b1z - g22 * b1y)
    h2y = g11 + (g22 * b1x - g02 * b1z)
    h2z = g21 + (g02 * b1y - g12 * b1x)
    proj = h2x * b2x + h2y * b2y + h2z * b2z
    gux, guy, guz = (h2x - proj * b2x), (h2y - proj * b2y), (h2z - proj * b2z)
    if ok2:  # b2 = u / |u|, u = r2 - (b1.r2) b1
        gux, guy, guz = gux / un, guy / un, guz / un
        bg = b1x * gux + b1y * guy + b1z * guz
        out[9], out[10], out[11] = gux - bg * b1x, guy - bg * b1y, guz - bg * b1z
        h1x -= s * gux + bg * x2
        h1y -= s * guy + bg * y2
        h1z -= s * guz + bg * z2
    else:  # b2 = w / |w|, w = b1 x axis: d/db1 = axis x dL/dw
        gwx, gwy, gwz = gux / wn, guy / wn, guz / wn
        h1x += ay * gwz - az * gwy
        h1y += az * gwx - ax * gwz
        h1z += ax * gwy - ay * gwx
        out[9] = out[10] = out[11] = 0.0
    if ok1:  # b1 = r1 / |r1|
        proj = h1x * b1x + h1y * b1y + h1z * b1z
        out[6], out[7], out[8] = (h1x - proj * b1x) / n1, (h1y - proj * b1y) / n1, (h1z - proj * b1z) / n1
    else:
        out[6] = out[7] = out[8] = 0.0


@numba.njit(cache=True, fastmath=_FM, inline="always")
def _embedding_grad(gd, ak, b, out):  # pragma: no cover - compiled
    """``dL/da_k = 2 sum_m gd_m (a_k - b_m)`` for one generated handle: ``gd (M,)``, ``ak (P,)``,
    ``b (M, P)`` -> ``out (P,)``, four targets at a time."""
    M, P = b.shape
    zero, two = ak.dtype.type(0.0), ak.dtype.type(2.0)
    total = zero
    for m in range(M):
        total += gd[m]
    for j in range(P):
        out[j] = two * total * ak[j]
    m = 0
    while m + 4 <= M:
        w0, w1, w2, w3 = two * gd[m], two * gd[m + 1], two * gd[m + 2], two * gd[m + 3]
        b0, b1, b2, b3 = b[m], b[m + 1], b[m + 2], b[m + 3]
        for j in range(P):
            out[j] -= w0 * b0[j] + w1 * b1[j] + w2 * b2[j] + w3 * b3[j]
        m += 4
    while m < M:
        w0, b0 = two * gd[m], b[m]
        for j in range(P):
            out[j] -= w0 * b0[j]
        m += 1


# --- distance-field embeddings at the probes ------------------------------------------------
# Constants are cast to the array dtype so that float32 stays float32 (and vectorises).


@_jit
def _box_embed(params, R, px, py, pz, out):  # pragma: no cover - compiled
    """Cuboid signed distance ``||(|q| - l)^+|| + min(max(|q| - l), 0)`` at each probe: ``out (N, P)``."""
    zero, eps = params.dtype.type(0.0), params.dtype.type(1e-12)
    for h in range(params.shape[0]):
        c0, c1, c2, l0, l1, l2 = params[h, 0], params[h, 1], params[h, 2], params[h, 3], params[h, 4], params[h, 5]
        r00, r01, r02 = R[h, 0, 0], R[h, 0, 1], R[h, 0, 2]
        r10, r11, r12 = R[h, 1, 0], R[h, 1, 1], R[h, 1, 2]
        r20, r21, r22 = R[h, 2, 0], R[h, 2, 1], R[h, 2, 2]
        for j in range(px.shape[0]):
            dx, dy, dz = px[j] - c0, py[j] - c1, pz[j] - c2
            d0 = abs(r00 * dx + r10 * dy + r20 * dz) - l0
            d1 = abs(r01 * dx + r11 * dy + r21 * dz) - l1
            d2 = abs(r02 * dx + r12 * dy + r22 * dz) - l2
            o0, o1, o2 = max(d0, zero), max(d1, zero), max(d2, zero)
            sq = o0 * o0 + o1 * o1 + o2 * o2
            out[h, j] = (np.sqrt(sq) if sq > eps else zero) + min(max(d0, max(d1, d2)), zero)


@_jit
def _box_backward(params, R, px, py, pz, gd, ea, eb, out):  # pragma: no cover - compiled
    """``dL/dparams (B*K, 12)`` (rotation included) from ``dL/dD gd (B, K, M)`` and the
    embeddings ``ea (B, K, P)``, ``eb (B, M, P)``: each handle's field gradient is formed
    on the fly (:func:`_embedding_grad`) and used while it is in cache."""
    zero, one, eps = params.dtype.type(0.0), params.dtype.type(1.0), params.dtype.type(1e-12)
    K = ea.shape[1]
    g = np.empty(px.shape[0], params.dtype)
    for h in range(params.shape[0]):
        _embedding_grad(gd[h // K, h % K], ea[h // K, h % K], eb[h // K], g)
        c0, c1, c2, l0, l1, l2 = params[h, 0], params[h, 1], params[h, 2], params[h, 3], params[h, 4], params[h, 5]
        r00, r01, r02 = R[h, 0, 0], R[h, 0, 1], R[h, 0, 2]
        r10, r11, r12 = R[h, 1, 0], R[h, 1, 1], R[h, 1, 2]
        r20, r21, r22 = R[h, 2, 0], R[h, 2, 1], R[h, 2, 2]
        gl0 = gl1 = gl2 = u0 = u1 = u2 = zero
        v00 = v01 = v02 = v10 = v11 = v12 = v20 = v21 = v22 = zero
        for j in range(px.shape[0]):
            gj = g[j]
            dx, dy, dz = px[j] - c0, py[j] - c1, pz[j] - c2
            q0 = r00 * dx + r10 * dy + r20 * dz
            q1 = r01 * dx + r11 * dy + r21 * dz
            q2 = r02 * dx + r12 * dy + r22 * dz
            d0, d1, d2 = abs(q0) - l0, abs(q1) - l1, abs(q2) - l2
            o0, o1, o2 = max(d0, zero), max(d1, zero), max(d2, zero)
            sq = o0 * o0 + o1 * o1 + o2 * o2
            big = sq > eps
            inv = one / np.sqrt(sq) if big else zero
            # inside, the gradient goes to the first axis of max(|q| - l)
            ins = (not big) & (max(d0, max(d1, d2)) < zero)
            f0 = ins & (d0 >= d1) & (d0 >= d2)
            f1 = ins & (not f0) & (d1 >= d2)
            f2 = ins & (not f0) & (not f1)
            w0 = gj * (o0 * inv + (one if f0 else zero))
            w1 = gj * (o1 * inv + (one if f1 else zero))
            w2 = gj * (o2 * inv + (one if f2 else zero))
            gl0 -= w0
            gl1 -= w1
            gl2 -= w2
            w0 = w0 if q0 > zero else (-w0 if q0 < zero else zero)
            w1 = w1 if q1 > zero else (-w1 if q1 < zero else zero)
            w2 = w2 if q2 > zero else (-w2 if q2 < zero else zero)
            u0 += w0
            u1 += w1
            u2 += w2
            v00 += dx * w0
            v01 += dx * w1
            v02 += dx * w2
            v10 += dy * w0
            v11 += dy * w1
            v12 += dy * w2
            v20 += dz * w0
            v21 += dz * w1
            v22 += dz * w2
        o = out[h]
        # q = R^T (p - c): dL/dc = -R u, dL/dR_ik = sum (p - c)_i dL/dq_k
        o[0] = -(r00 * u0 + r01 * u1 + r02 * u2)
        o[1] = -(r10 * u0 + r11 * u1 + r12 * u2)
        o[2] = -(r20 * u0 + r21 * u1 + r22 * u2)
        o[3], o[4], o[5] = gl0, gl1, gl2
        _rotation_backward(params[h], v00, v01, v02, v10, v11, v12, v20, v21, v22, o)


@_jit
def _sphere_embed(params, px, py, pz, out):  # pragma: no cover - compiled
    """The paper's sphere-triangle distance ``min_i ||p - c_i|| - r_i`` at each probe: ``out (N, P)``."""
    zero, eps = params.dtype.type(0.0), params.dtype.type(1e-12)
    for h in range(params.shape[0]):
        p = params[h]
        r0, r1, r2 = p[0], p[1], p[2]
        a0, a1, a2, b0, b1, b2, e0, e1, e2 = p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11]
        for j in range(px.shape[0]):
            x, y, z = px[j], py[j], pz[j]
            sa = (x - a0) ** 2 + (y - a1) ** 2 + (z - a2) ** 2
            sb = (x - b0) ** 2 + (y - b1) ** 2 + (z - b2) ** 2
            se = (x - e0) ** 2 + (y - e1) ** 2 + (z - e2) ** 2
            va = (np.sqrt(sa) if sa > eps else zero) - r0
            vb = (np.sqrt(sb) if sb > eps else zero) - r1
            ve = (np.sqrt(se) if se > eps else zero) - r2
            out[h, j] = min(va, min(vb, ve))


@_jit
def _sphere_backward(params, px, py, pz, gd, ea, eb, out):  # pragma: no cover - compiled
    """``dL/dparams (B*K, 12)`` of the sphere distance (each probe's gradient goes to its
    nearest sphere), from ``gd``, ``ea``, ``eb`` as in :func:`_box_backward`."""
    zero, one, eps = params.dtype.type(0.0), params.dtype.type(1.0), params.dtype.type(1e-12)
    K = ea.shape[1]
    g = np.empty(px.shape[0], params.dtype)
    for h in range(params.shape[0]):
        _embedding_grad(gd[h // K, h % K], ea[h // K, h % K], eb[h // K], g)
        p = params[h]
        r0, r1, r2 = p[0], p[1], p[2]
        a0, a1, a2, b0, b1, b2, e0, e1, e2 = p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11]
        gr0 = gr1 = gr2 = ga0 = ga1 = ga2 = gb0 = gb1 = gb2 = ge0 = ge1 = ge2 = zero
        for j in range(px.shape[0]):
            gj = g[j]
            x, y, z = px[j], py[j], pz[j]
            sa = (x - a0) ** 2 + (y - a1) ** 2 + (z - a2) ** 2
            sb = (x - b0) ** 2 + (y - b1) ** 2 + (z - b2) ** 2
            se = (x - e0) ** 2 + (y - e1) ** 2 + (z - e2) ** 2
            na = np.sqrt(sa) if sa > eps else zero
            nb = np.sqrt(sb) if sb > eps else zero
            ne = np.sqrt(se) if se > eps else zero
            va, vb, ve = na - r0, nb - r1, ne - r2
            # the first sphere attaining the minimum takes the gradient (as torch's min does)
            fa = (va <= vb) & (va <= ve)
            fb = (not fa) & (vb <= ve)
            fe = (not fa) & (not fb)
            wa = gj if fa else zero
            wb = gj if fb else zero
            we = gj if fe else zero
            gr0 -= wa
            gr1 -= wb
            gr2 -= we
            wa = wa / na if na > zero else zero
            wb = wb / nb if nb > zero else zero
            we = we / ne if ne > zero else zero
            ga0 -= wa * (x - a0)
            ga1 -= wa * (y - a1)
            ga2 -= wa * (z - a2)
            gb0 -= wb * (x - b0)
            gb1 -= wb * (y - b1)
            gb2 -= wb * (z - b2)
            ge0 -= we * (x - e0)
            ge1 -= we * (y - e1)
            ge2 -= we * (z - e2)
        o = out[h]
        o[0], o[1], o[2], o[3], o[4], o[5] = gr0, gr1, gr2, ga0, ga1, ga2
        o[6], o[7], o[8], o[9], o[10], o[11] = gb0, gb1, gb2, ge0, ge1, ge2


# --- the similarity D and the set losses ----------------------------------------------------


@_jit
def _pairwise(a, b, out):  # pragma: no cover - compiled
    """``D = sum_p (a_p - b_p)^2`` (eq. 2): ``a (B, K, P), b (B, M, P) -> out (B, K, M)``, four targets at a time."""
    B, K, P = a.shape
    M = b.shape[1]
    zero = a.dtype.type(0.0)
    for i in range(B):
        for k in range(K):
            ak = a[i, k]
            m = 0
            while m + 4 <= M:
                b0, b1, b2, b3 = b[i, m], b[i, m + 1], b[i, m + 2], b[i, m + 3]
                s0 = s1 = s2 = s3 = zero
                for j in range(P):
                    x = ak[j]
                    t0, t1, t2, t3 = x - b0[j], x - b1[j], x - b2[j], x - b3[j]
                    s0 += t0 * t0
                    s1 += t1 * t1
                    s2 += t2 * t2
                    s3 += t3 * t3
                out[i, k, m], out[i, k, m + 1], out[i, k, m + 2], out[i, k, m + 3] = s0, s1, s2, s3
                m += 4
            while m < M:
                bm = b[i, m]
                s0 = zero
                for j in range(P):
                    t0 = ak[j] - bm[j]
                    s0 += t0 * t0
                out[i, k, m] = s0
                m += 1
def sorting_network(n: int) -> np.ndarray:
    """Comparators ``(C, 2)`` of Batcher's odd-even merge sort for ``n`` keys (``i < j``: min to ``i``).

    Built for the next power of two, keeping only comparators inside ``[0, n)``: padding keys
    would be +inf and never move, so the others are the network for ``n``.
    """
    size = 1
    while size < n:
        size *= 2
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p) and i + j + k < n:
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


@_jit
def _sort_columns(key, idx, n, network):  # pragma: no cover - compiled
    """Sort the first ``n`` columns of ``key (K, L)`` ascending, ties by ``idx``, permuting ``idx`` alike.

    All columns go through the same comparators, so the inner loop is one long vector.
    """
    for c in range(network.shape[0]):
        ki, kj, ii, ij = key[network[c, 0]], key[network[c, 1]], idx[network[c, 0]], idx[network[c, 1]]
        for lane in range(n):
            a, b, ia, ib = ki[lane], kj[lane], ii[lane], ij[lane]
            swap = (b < a) | ((b == a) & (ib < ia))
            ki[lane] = b if swap else a
            kj[lane] = a if swap else b
            ii[lane] = ib if swap else ia
            ij[lane] = ia if swap else ib


@_jit
def _precision(dist, e, mask, scale, arg, ge_p):  # pragma: no cover - compiled
    """``sum_b P_b`` (eq. 3); ``arg (B, K)`` each generated handle's nearest real target (-1: none).

    NaN wins the min, as in torch. ``ge_p = scale * dP/de``.
    """
    B, K, M = dist.shape
    big = dist.dtype.type(_BIG)
    total = 0.0
    for b in range(B):
        for k in range(K):
            best, nan = big, 0
            for m in range(M):
                d = dist[b, k, m] if mask[b, m] else big
                best = d if d < best else best
                nan += d != d
            a = -1
            for m in range(M):
                d = dist[b, k, m]
                if mask[b, m] and (d == best or (nan > 0 and d != d)):
                    a = m
                    break
            if nan > 0:
                best = dist[b, k, a]
            arg[b, k] = a
            total += e[b, k] * best
            ge_p[b, k] = scale * best
    return total


@_jit
def _coverage(dist, e, mask, network, scale, lanes, gd_c, ge_c):  # pragma: no cover - compiled
    """``sum_b C_b`` (eq. 4) and ``scale`` times its gradients w.r.t. ``dist`` and ``e``.

    Works on lanes ``(b, m)``, one per target, about ``lanes`` at a time (small enough to stay
    in cache): the target's column of ``D`` is sorted by the network (ties by index), then
    swept forward (``S``, weights) and back (``T``, see the module docstring) as one vector.
    """
    B, K, M = dist.shape
    zero, one = dist.dtype.type(0.0), dist.dtype.type(1.0)
    scale = dist.dtype.type(scale)
    chunk = max(1, lanes // M)
    L = chunk * M
    key = np.empty((K, L), dist.dtype)  # sorted D, then the coverage weights e_i S_i
    idx = np.empty((K, L), np.int32)
    es = np.empty((K, L), dist.dtype)  # sorted e (0 on padded targets)
    acc = np.empty((K, L), dist.dtype)  # S_i, then dC/de_i
    s = np.empty(L, dist.dtype)
    t = np.empty(L, dist.dtype)
    total = zero
    nan = False
    ge_c[:] = zero
    for b0 in range(0, B, chunk):
        nb = min(chunk, B - b0)
        n = nb * M
        for k in range(K):
            kk = key[k]
            ik = idx[k]
            for bb in range(nb):
                row = dist[b0 + bb, k]
                for m in range(M):
                    d = row[m]
                    nan |= d != d
                    kk[bb * M + m] = d if d == d else np.inf
                    ik[bb * M + m] = k
        _sort_columns(key, idx, n, network)
        for bb in range(nb):
            eb = e[b0 + bb]
            for m in range(M):
                lane = bb * M + m
                real = mask[b0 + bb, m]
                for i in range(K):
                    es[i, lane] = eb[idx[i, lane]] if real else zero
        for lane in range(n):
            s[lane] = one
            t[lane] = zero
        for i in range(K):  # forward: S_i = prod_{j<i} (1 - e_j), C = sum_i d_i e_i S_i
            di, ei, si = key[i], es[i], acc[i]
            for lane in range(n):
                si[lane] = s[lane]
                total += di[lane] * ei[lane] * s[lane]
                s[lane] *= one - ei[lane]
        for i in range(K - 1, -1, -1):  # backward: dC/de_i = S_i (d_i - T_i)
            di, ei, si = key[i], es[i], acc[i]
            for lane in range(n):
                d, ev, sv = di[lane], ei[lane], si[lane]
                si[lane] = scale * sv * (d - t[lane])
                t[lane] = d * ev + (one - ev) * t[lane]
                di[lane] = scale * ev * sv
        for bb in range(nb):
            b = b0 + bb
            for m in range(M):
                lane = bb * M + m
                if not mask[b, m]:
                    for k in range(K):
                        gd_c[b, k, m] = zero
                    continue
                for i in range(K):
                    k = idx[i, lane]
                    gd_c[b, k, m] = key[i, lane]
                    ge_c[b, k] += acc[i, lane]
    return np.nan if nan else total


@_jit
def _combine(gp, gc, scale, e, arg, gd_c, ge_p, ge_c, gd, ge):  # pragma: no cover - compiled
    """``gd = gp dP/dD + gc dC/dD`` and ``ge = gp dP/de + gc dC/de`` (batch mean included)."""
    B, K, M = gd_c.shape
    gp, gc, scale = e.dtype.type(gp), e.dtype.type(gc), e.dtype.type(scale)
    for b in range(B):
        for k in range(K):
            ge[b, k] = gp * ge_p[b, k] + gc * ge_c[b, k]
            for m in range(M):
                gd[b, k, m] = gc * gd_c[b, k, m]
            if arg[b, k] >= 0:
                gd[b, k, arg[b, k]] += gp * scale * e[b, k]


# --- autograd ----------------------------------------------------------------------------------


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


@functools.lru_cache(maxsize=64)
def _network(n: int) -> np.ndarray:
    return sorting_network(n)


class _Terms:
    """The set-loss part shared by both functions: forward values, then gradients on demand."""

    def __init__(self, dist: np.ndarray, e: np.ndarray, mask: np.ndarray):
        B, K, _ = dist.shape
        self.scale = scale = 1.0 / B
        self.e, self.arg = e, np.empty((B, K), np.int64)
        self.ge_p, self.ge_c, self.gd_c = np.empty_like(e), np.empty_like(e), np.empty_like(dist)
        p = _precision(dist, e, mask, scale, self.arg, self.ge_p)
        c = _coverage(dist, e, mask, _network(K), scale, _LANES, self.gd_c, self.ge_c)
        dtype = torch.from_numpy(dist[:0, 0, 0]).dtype
        self.values = torch.tensor(p * scale, dtype=dtype), torch.tensor(c * scale, dtype=dtype)

    def grads(self, gp: torch.Tensor, gc: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """``dL/dD`` and ``dL/de`` given ``dL/dP = gp`` and ``dL/dC = gc``."""
        gd, ge = np.empty_like(self.gd_c), np.empty_like(self.e)
        _combine(float(gp), float(gc), self.scale, self.e, self.arg, self.gd_c, self.ge_p, self.ge_c, gd, ge)
        return gd, ge


class _SetTerms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, dist, e, mask):
        ctx.terms = _Terms(_np(dist), _np(e), _np(mask))
        return ctx.terms.values

    @staticmethod
    def backward(ctx, gp, gc):
        gd, ge = ctx.terms.grads(gp, gc)
        return torch.from_numpy(gd), torch.from_numpy(ge), None


@numba.njit(cache=True)
def _field_forward(a, t, e, mask, probes_t, box, network, scale, lanes):  # pragma: no cover - compiled
    """Everything up to the loss values in one compiled call (no Python between the passes).

    ``a (B, K, 12)``, ``t (B, M, 12)``, ``probes_t (3, P)``. Returns ``P``, ``C`` (batch means)
    and what the backward needs.
    """
    B, K, _ = a.shape
    M, n = t.shape[1], probes_t.shape[1]
    px, py, pz = probes_t[0], probes_t[1], probes_t[2]
    a2, t2 = a.reshape(B * K, 12), t.reshape(B * M, 12)
    emb_a, emb_b = np.empty((B * K, n), a.dtype), np.empty((B * M, n), a.dtype)
    R = np.empty((B * K, 3, 3), a.dtype)
    if box:
        Rt = np.empty((B * M, 3, 3), a.dtype)
        _rotations(a2, R)
        _rotations(t2, Rt)
        _box_embed(a2, R, px, py, pz, emb_a)
        _box_embed(t2, Rt, px, py, pz, emb_b)
    else:
        _sphere_embed(a2, px, py, pz, emb_a)
        _sphere_embed(t2, px, py, pz, emb_b)
    ea, eb = emb_a.reshape(B, K, n), emb_b.reshape(B, M, n)
    dist = np.empty((B, K, M), a.dtype)
    _pairwise(ea, eb, dist)
    arg = np.empty((B, K), np.int64)
    ge_p, ge_c, gd_c = np.empty_like(e), np.empty_like(e), np.empty_like(dist)
    p = _precision(dist, e, mask, scale, arg, ge_p)
    c = _coverage(dist, e, mask, network, scale, lanes, gd_c, ge_c)
    return p * scale, c * scale, (R, ea, eb, arg, ge_p, ge_c, gd_c)


@numba.njit(cache=True)
def _field_backward(gp, gc, scale, a, e, probes_t, box, want_pred, saved):  # pragma: no cover - compiled
    """``dL/dpred (B, K, 12)`` (zeros unless ``want_pred``) and ``dL/de`` given ``dL/dP, dL/dC``."""
    R, ea, eb, arg, ge_p, ge_c, gd_c = saved
    B, K = ea.shape[0], ea.shape[1]
    gd, ge = np.empty_like(gd_c), np.empty_like(e)
    _combine(gp, gc, scale, e, arg, gd_c, ge_p, ge_c, gd, ge)
    out = np.zeros((B * K, 12), a.dtype)
    if want_pred:
        px, py, pz = probes_t[0], probes_t[1], probes_t[2]
        if box:
            _box_backward(a.reshape(B * K, 12), R, px, py, pz, gd, ea, eb, out)
        else:
            _sphere_backward(a.reshape(B * K, 12), px, py, pz, gd, ea, eb, out)
    return out.reshape(B, K, 12), ge


class _FieldTerms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, pred, e, target, mask, probes, kind):
        a, e_np, probes_t = _np(pred), _np(e), np.ascontiguousarray(_np(probes).T)
        box = kind == "cuboid"
        B, K = a.shape[0], a.shape[1]
        p, c, saved = _field_forward(a, _np(target), e_np, _np(mask), probes_t, box, _network(K), 1.0 / B, _LANES)
        ctx.inputs = (1.0 / B, a, e_np, probes_t, box, saved)
        dtype = pred.dtype
        return torch.tensor(p, dtype=dtype), torch.tensor(c, dtype=dtype)

    @staticmethod
    def backward(ctx, gp, gc):
        scale, a, e_np, probes_t, box, saved = ctx.inputs
        want = bool(ctx.needs_input_grad[0])
        gpred, ge = _field_backward(float(gp), float(gc), scale, a, e_np, probes_t, box, want, saved)
        return (torch.from_numpy(gpred) if want else None), torch.from_numpy(ge), None, None, None, None


@functools.lru_cache(maxsize=16)
def _all_real(B: int, M: int) -> torch.Tensor:
    return torch.ones(B, M, dtype=torch.bool)


def _mask(target_mask: torch.Tensor | None, B: int, M: int) -> torch.Tensor:
    return _all_real(B, M) if target_mask is None else target_mask.to(torch.bool)


def _cpu(*ts: torch.Tensor | None) -> bool:
    return all(t is None or t.device.type == "cpu" for t in ts)


def _fused_kind(handle_type: HandleType) -> str | None:
    """The fused field kernel matching the handle type's similarity distance, if there is one."""
    if handle_type.distance is _cuboid.signed_distance:
        return "cuboid"
    if handle_type.distance is _st.sphere_distance:
        return "sphere_triangle"
    return None


def set_applies(dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None) -> bool:
    """Whether :func:`set_terms` takes these inputs: CPU, one float dtype, ``dist (B, K, M)`` with ``K, M > 0``."""
    return (
        _cpu(dist, existence, target_mask)
        and dist.dtype in (torch.float32, torch.float64)
        and existence.dtype == dist.dtype
        and dist.dim() == 3
        and existence.shape == dist.shape[:2]
        and dist.shape[1] > 0
        and dist.shape[2] > 0
        and (target_mask is None or target_mask.shape == (dist.shape[0], dist.shape[2]))
    )


def field_applies(
    handle_type: HandleType,
    pred: torch.Tensor,
    existence: torch.Tensor,
    target: torch.Tensor,
    probes: torch.Tensor,
    target_mask: torch.Tensor | None = None,
) -> bool:
    """Whether :func:`field_terms` takes these inputs: a handle type with a fused field, CPU
    tensors of one float dtype, ``(B, K, 12)`` and ``(B, M, 12)`` sets, ``(P, 3)`` probes and
    no gradient wanted for the targets or the probes."""
    return (
        _fused_kind(handle_type) is not None
        and _cpu(pred, existence, target, probes, target_mask)
        and pred.dtype in (torch.float32, torch.float64)
        and existence.dtype == target.dtype == pred.dtype
        and pred.dim() == 3
        and target.dim() == 3
        and pred.shape[0] == target.shape[0]
        and pred.shape[2] == target.shape[2] == 12
        and existence.shape == pred.shape[:2]
        and pred.shape[1] > 0
        and target.shape[1] > 0
        and probes.dim() == 2
        and probes.shape[0] > 0
        and probes.shape[1] == 3
        and (target_mask is None or target_mask.shape == target.shape[:2])
        and not target.requires_grad
        and not probes.requires_grad
    )


def set_terms(
    dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(P, C)`` (eq. 3, 4) from ``dist (B, K, M)``, averaged over the batch; see :func:`set_applies`."""
    return _SetTerms.apply(dist, existence, _mask(target_mask, dist.shape[0], dist.shape[2]))


def field_terms(
    handle_type: HandleType,
    pred: torch.Tensor,
    existence: torch.Tensor,
    target: torch.Tensor,
    probes: torch.Tensor,
    target_mask: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(P, C)`` with ``D`` the distance-field similarity (eq. 2) between generated handles
    ``pred (B, K, 12)`` and targets ``(B, M, 12)``, averaged over the batch; see :func:`field_applies`."""
    mask = _mask(target_mask, target.shape[0], target.shape[1])
    return _FieldTerms.apply(pred, existence, target, mask, probes.to(pred.dtype), _fused_kind(handle_type))
