"""The paper's set losses in numba, forward and backward (backend ``"fused"``).

:func:`field_terms` computes, from handle *parameters*, everything between the network and
the loss in a handful of compiled passes: the distance-field embeddings of generated and
target handles at the probes, the pairwise similarity ``D`` (eq. 2), precision ``P``
(eq. 3) and coverage ``C`` (eq. 4), plus the exact gradients. :func:`set_terms` does the
last step only, from a precomputed ``D`` (the L2 ablation, or handle types without a fused
field). In eager PyTorch the same computation is ~150 small ops (rotation, field, matmul,
sort, gather, cumprod, masked min) whose overhead is several milliseconds per batch.

The fields come from :mod:`.fields`, the rotation from :mod:`.rotation`. The tensor set
losses in :mod:`shapehandles.losses` and the kernels of :mod:`shapehandles.kernels` stay the
reference and the training default (training opts in with ``--backend fused``;
docs/training.md says why it is not the default). ``tests/test_fused_set_losses.py`` checks
these kernels against them and against the looped reference, values and gradients, including
masks, ties, degenerate rotations and NaN inputs. Unlike the tensor path's
``|a|^2 + |b|^2 - 2 a.b``, ``D`` here is ``sum (a - b)^2``, exact down to 0.

Coverage sorts the generated handles by ``D`` for each target. With ``S_i = prod_{j<i}(1-e_j)``
in sorted order, ``C = sum_i d_i e_i S_i``, so ``dC/dd_i = e_i S_i`` and
``dC/de_i = S_i (d_i - T_i)`` with the suffix sums ``T_i = d_{i+1} e_{i+1} + (1 - e_{i+1}) T_{i+1}``
(``T_last = 0``): one pass each way, no division by ``1 - e``. The ``"uncovered-cost"`` reading
adds ``S_{K+1} d_K`` (``d_K`` the largest ``D``, held constant): the same sweeps with
``T_last = d_K``.
"""

from __future__ import annotations

import functools

import numba
import numpy as np
import torch

from shapehandles.fused.fields import as_numpy, box_row, box_row_grad, sphere_row, sphere_row_grad
from shapehandles.fused.rotation import rotation_backward, rotations
from shapehandles.handles import HandleType
from shapehandles.loss_kinds import COVERAGES, Coverage

# Reassociation lets LLVM vectorise the probe loops; no "no-NaN/no-inf" assumptions, so NaN
# inputs propagate as they do in the tensor path.
_FM = {"nsz", "contract", "reassoc", "arcp"}
_BIG = 1e6  # what the tensor path's masked min returns when a shape has no target handle
_LANES = 128  # coverage lanes (targets) per pass: key and index rows stay in L1


def _jit(fn):
    return numba.njit(cache=True, fastmath=_FM)(fn)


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


# --- distance-field embeddings at the probes, in the array's own float type ---------------------


@_jit
def _box_embed(params, R, px, py, pz, out):  # pragma: no cover - compiled
    """Cuboid fields ``out (N, P)`` of ``params (N, 12)`` with rotations ``R (N, 3, 3)``."""
    zero, eps = params.dtype.type(0.0), params.dtype.type(1e-12)
    for h in range(params.shape[0]):
        box_row(params[h], R[h], px, py, pz, zero, eps, out[h])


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
        grads = box_row_grad(params[h], R[h], px, py, pz, g, zero, one, eps)
        o = out[h]
        o[0], o[1], o[2], o[3], o[4], o[5] = grads[0], grads[1], grads[2], grads[3], grads[4], grads[5]
        rotation_backward(params[h], grads[6], grads[7], grads[8], grads[9], grads[10], grads[11], grads[12], grads[13],
                          grads[14], o)


@_jit
def _sphere_embed(params, px, py, pz, out):  # pragma: no cover - compiled
    """Sphere-triangle fields ``out (N, P)`` of ``params (N, 12)``."""
    zero, eps = params.dtype.type(0.0), params.dtype.type(1e-12)
    for h in range(params.shape[0]):
        sphere_row(params[h], px, py, pz, zero, eps, out[h])


@_jit
def _sphere_backward(params, px, py, pz, gd, ea, eb, out):  # pragma: no cover - compiled
    """``dL/dparams (B*K, 12)`` of the sphere fields into ``out``, from ``gd``,
    ``ea``, ``eb`` as in :func:`_box_backward`."""
    zero, eps = params.dtype.type(0.0), params.dtype.type(1e-12)
    K = ea.shape[1]
    g = np.empty(px.shape[0], params.dtype)
    for h in range(params.shape[0]):
        _embedding_grad(gd[h // K, h % K], ea[h // K, h % K], eb[h // K], g)
        sphere_row_grad(params[h], px, py, pz, g, zero, eps, out[h])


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
def _coverage(dist, e, mask, network, scale, lanes, uncovered, gd_c, ge_c):  # pragma: no cover - compiled
    """``sum_b C_b`` (eq. 4) and ``scale`` times its gradients w.r.t. ``dist`` and ``e``.

    Works on lanes ``(b, m)``, one per target, about ``lanes`` at a time (small enough to stay
    in cache): the target's column of ``D`` is sorted by the network (ties by index), then
    swept forward (``S``, weights) and back (``T``, see the module docstring) as one vector.
    ``uncovered``: the ``"uncovered-cost"`` reading (``S_{K+1}`` times the largest ``D``).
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
        if uncovered:
            for bb in range(nb):
                for m in range(M):
                    if mask[b0 + bb, m]:
                        t[bb * M + m] = key[K - 1, bb * M + m]
        for i in range(K):  # forward: S_i = prod_{j<i} (1 - e_j), C = sum_i d_i e_i S_i
            di, ei, si = key[i], es[i], acc[i]
            for lane in range(n):
                si[lane] = s[lane]
                total += di[lane] * ei[lane] * s[lane]
                s[lane] *= one - ei[lane]
        for lane in range(n):  # the uncovered cost (t is 0 unless the reading asks for it)
            total += s[lane] * t[lane]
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


@functools.lru_cache(maxsize=64)
def _network(n: int) -> np.ndarray:
    return sorting_network(n)


class _Terms:
    """The set-loss part shared by both functions: forward values, then gradients on demand."""

    def __init__(self, dist: np.ndarray, e: np.ndarray, mask: np.ndarray, uncovered: bool):
        B, K, _ = dist.shape
        self.scale = scale = 1.0 / B
        self.e, self.arg = e, np.empty((B, K), np.int64)
        self.ge_p, self.ge_c, self.gd_c = np.empty_like(e), np.empty_like(e), np.empty_like(dist)
        p = _precision(dist, e, mask, scale, self.arg, self.ge_p)
        c = _coverage(dist, e, mask, _network(K), scale, _LANES, uncovered, self.gd_c, self.ge_c)
        dtype = torch.from_numpy(dist[:0, 0, 0]).dtype
        self.values = torch.tensor(p * scale, dtype=dtype), torch.tensor(c * scale, dtype=dtype)

    def grads(self, gp: torch.Tensor, gc: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """``dL/dD`` and ``dL/de`` given ``dL/dP = gp`` and ``dL/dC = gc``."""
        gd, ge = np.empty_like(self.gd_c), np.empty_like(self.e)
        _combine(float(gp), float(gc), self.scale, self.e, self.arg, self.gd_c, self.ge_p, self.ge_c, gd, ge)
        return gd, ge


class _SetTerms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, dist, e, mask, uncovered):
        ctx.terms = _Terms(as_numpy(dist), as_numpy(e), as_numpy(mask), uncovered)
        return ctx.terms.values

    @staticmethod
    def backward(ctx, gp, gc):
        gd, ge = ctx.terms.grads(gp, gc)
        return torch.from_numpy(gd), torch.from_numpy(ge), None, None


@numba.njit(cache=True)
def _field_forward(a, t, e, mask, probes_t, box, network, scale, lanes, uncovered):  # pragma: no cover - compiled
    """Everything up to the loss values in one compiled call (no Python between the passes).

    ``a (B, K, D)``, ``t (B, M, D)``, ``probes_t (3, P)``; ``box`` picks the box field, else the
    spheres. Returns ``P``, ``C`` (batch means) and what the backward needs.
    """
    B, K, _ = a.shape
    M, n = t.shape[1], probes_t.shape[1]
    px, py, pz = probes_t[0], probes_t[1], probes_t[2]
    a2, t2 = a.reshape(B * K, a.shape[2]), t.reshape(B * M, t.shape[2])
    emb_a, emb_b = np.empty((B * K, n), a.dtype), np.empty((B * M, n), a.dtype)
    R = np.empty((B * K, 3, 3), a.dtype)
    if box:
        Rt = np.empty((B * M, 3, 3), a.dtype)
        rotations(a2, R)
        rotations(t2, Rt)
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
    c = _coverage(dist, e, mask, network, scale, lanes, uncovered, gd_c, ge_c)
    return p * scale, c * scale, (R, ea, eb, arg, ge_p, ge_c, gd_c)


@numba.njit(cache=True)
def _field_backward(gp, gc, scale, a, e, probes_t, box, want_pred, saved):  # pragma: no cover - compiled
    """``dL/dpred (B, K, D)`` (zeros unless ``want_pred``) and ``dL/de`` given ``dL/dP, dL/dC``."""
    R, ea, eb, arg, ge_p, ge_c, gd_c = saved
    B, K = ea.shape[0], ea.shape[1]
    gd, ge = np.empty_like(gd_c), np.empty_like(e)
    _combine(gp, gc, scale, e, arg, gd_c, ge_p, ge_c, gd, ge)
    D = a.shape[2]
    out = np.zeros((B * K, D), a.dtype)
    if want_pred:
        px, py, pz = probes_t[0], probes_t[1], probes_t[2]
        if box:
            _box_backward(a.reshape(B * K, D), R, px, py, pz, gd, ea, eb, out)
        else:
            _sphere_backward(a.reshape(B * K, D), px, py, pz, gd, ea, eb, out)
    return out.reshape(B, K, D), ge


class _FieldTerms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, pred, e, target, mask, probes, field, uncovered):
        a, e_np, probes_t = as_numpy(pred), as_numpy(e), np.ascontiguousarray(as_numpy(probes).T)
        box = field == "box"
        B, K = a.shape[0], a.shape[1]
        t, m = as_numpy(target), as_numpy(mask)
        p, c, saved = _field_forward(a, t, e_np, m, probes_t, box, _network(K), 1.0 / B, _LANES, uncovered)
        ctx.inputs = (1.0 / B, a, e_np, probes_t, box, saved)
        dtype = pred.dtype
        return torch.tensor(p, dtype=dtype), torch.tensor(c, dtype=dtype)

    @staticmethod
    def backward(ctx, gp, gc):
        scale, a, e_np, probes_t, box, saved = ctx.inputs
        want = bool(ctx.needs_input_grad[0])
        gpred, ge = _field_backward(float(gp), float(gc), scale, a, e_np, probes_t, box, want, saved)
        return (torch.from_numpy(gpred) if want else None), torch.from_numpy(ge), None, None, None, None, None


@functools.lru_cache(maxsize=16)
def _all_real(B: int, M: int) -> torch.Tensor:
    return torch.ones(B, M, dtype=torch.bool)


def _mask(target_mask: torch.Tensor | None, B: int, M: int) -> torch.Tensor:
    return _all_real(B, M) if target_mask is None else target_mask.to(torch.bool)


def _uncovered(reading: Coverage) -> bool:
    """Whether ``reading`` is ``"uncovered-cost"`` (ValueError for an unknown one)."""
    if reading not in COVERAGES:
        raise ValueError(f"unknown coverage reading {reading!r}; use one of {', '.join(COVERAGES)}")
    return reading == "uncovered-cost"


def _cpu(*ts: torch.Tensor | None) -> bool:
    return all(t is None or t.device.type == "cpu" for t in ts)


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


def field_applies(handle_type: HandleType, pred: torch.Tensor, existence: torch.Tensor, target: torch.Tensor,
                  probes: torch.Tensor, target_mask: torch.Tensor | None = None) -> bool:
    """Whether :func:`field_terms` takes these inputs: a handle type with a fused field, CPU
    tensors of one float dtype, ``(B, K, D)`` and ``(B, M, D)`` sets of the type's ``D``
    parameters, ``(P, 3)`` probes and no gradient wanted for the targets or the probes."""
    return (
        handle_type.fused_field is not None
        and _cpu(pred, existence, target, probes, target_mask)
        and pred.dtype in (torch.float32, torch.float64)
        and existence.dtype == target.dtype == pred.dtype
        and pred.dim() == 3
        and target.dim() == 3
        and pred.shape[0] == target.shape[0]
        and pred.shape[2] == target.shape[2] == handle_type.num_params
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
    dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None, reading: Coverage = "paper"
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(P, C)`` (eq. 3, 4; ``reading`` as in :func:`shapehandles.losses.coverage`) from
    ``dist (B, K, M)``, averaged over the batch; see :func:`set_applies`."""
    return _SetTerms.apply(dist, existence, _mask(target_mask, dist.shape[0], dist.shape[2]), _uncovered(reading))


def field_terms(handle_type: HandleType, pred: torch.Tensor, existence: torch.Tensor, target: torch.Tensor,
                probes: torch.Tensor, target_mask: torch.Tensor | None = None,
                reading: Coverage = "paper") -> tuple[torch.Tensor, torch.Tensor]:
    """``(P, C)`` with ``D`` the distance-field similarity (eq. 2) between generated handles
    ``pred (B, K, D)`` and targets ``(B, M, D)``, averaged over the batch; ``reading`` as in
    :func:`shapehandles.losses.coverage`; see :func:`field_applies`."""
    mask = _mask(target_mask, target.shape[0], target.shape[1])
    return _FieldTerms.apply(pred, existence, target, mask, probes.to(pred.dtype), handle_type.fused_field,
                             _uncovered(reading))
