"""Sample-quality metrics of a generative model: MMD-CD, COV-CD, 1-NNA-CD and the code spectrum.

The field's convention (Achlioptas et al. 2018; Yang et al. 2019, PointFlow) between a set S of
generated point clouds and a reference set R of held-out shapes, with PointFlow's squared
Chamfer distance ``CD(X, Y) = mean_x min_y |x - y|^2 + mean_y min_x |x - y|^2``:

* ``MMD-CD`` = mean over r in R of min over s in S of CD(r, s) (fidelity; lower is better);
* ``COV-CD`` = fraction of R that is the nearest reference of at least one s (diversity);
* ``1-NNA-CD`` = leave-one-out accuracy of the 1-nearest-neighbour classifier on S ∪ R
  (labels sample / reference): 0.5 is ideal, 1.0 means every cloud is told apart, below 0.5
  means the samples copy the references.

A cloud with no points (a sample with no existing handle: no surface) is at CD = inf from
everything, so it is the worst possible sample: it is never the nearest sample of a reference
(MMD, COV) and it covers nothing, and in 1-NNA it has no neighbour and counts as told apart.
Exact ties (they come from duplicate clouds) are broken so that the metrics do not depend on
the order of the sets: a sample equally near several references covers all of them, and in
1-NNA a cloud whose nearest neighbours (equal distance) carry both labels scores the fraction
of them with its own label, the expected accuracy of a random pick among them.

The CD matrix is one fused numba kernel (distance and min in registers, never a P x Q matrix
in memory), parallel over pairs, in float32 with float64 means: in the canonical frame (|x| <= 1)
the difference form ``(x - y)^2`` has no cancellation, so float32 is accurate to ~1e-7 relative,
is exactly 0 for identical clouds and exactly symmetric, and runs twice as fast as float64. A
batched torch matmul (``|x|^2 + |y|^2 - 2 x.y``) was 13x slower here: with 3 coordinates it is
bound by writing and re-reading the P x Q matrix.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numba
import numpy as np

_FM = {"nsz", "contract", "reassoc", "arcp"}  # vectorised mins and sums; inf stays meaningful
_PAIRS_PER_CALL = 4096  # pairs per kernel call: a progress step, and a bound on the index arrays


@numba.njit(cache=True, fastmath=_FM, boundscheck=False)
def _mean_nearest(x: np.ndarray, nx: int, y: np.ndarray, ny: int, buf: np.ndarray) -> float:
    """Mean over the first ``ny`` columns of ``y (3, P)`` of the squared distance to the nearest
    of the first ``nx`` columns of ``x``; the inner loop runs over ``y`` so that it vectorises."""
    for j in range(ny):
        buf[j] = np.inf
    for i in range(nx):
        a0, a1, a2 = x[0, i], x[1, i], x[2, i]
        for j in range(ny):
            d = (a0 - y[0, j]) ** 2 + (a1 - y[1, j]) ** 2 + (a2 - y[2, j]) ** 2
            buf[j] = min(buf[j], d)
    s = 0.0
    for j in range(ny):
        s += buf[j]
    return s / ny


@numba.njit(cache=True, fastmath=_FM, boundscheck=False, parallel=True)
def _chamfer_pairs(a, na, b, nb, ia, ib, out) -> None:
    """``out[k] = CD(a[ia[k]], b[ib[k]])`` for padded clouds ``(n, 3, P)`` with counts ``na``, ``nb``."""
    for k in numba.prange(len(ia)):
        i, j = ia[k], ib[k]
        if na[i] == 0 or nb[j] == 0:
            out[k] = np.inf
            continue
        buf = np.empty(max(na[i], nb[j]), dtype=a.dtype)
        out[k] = _mean_nearest(a[i], na[i], b[j], nb[j], buf) + _mean_nearest(b[j], nb[j], a[i], na[i], buf)


def _packed(clouds: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Clouds ``(P_i, 3)`` as one float32 ``(n, 3, max P)`` array (coordinates first) and the counts."""
    counts = np.array([len(c) for c in clouds], dtype=np.int64)
    packed = np.zeros((len(clouds), 3, max(1, int(counts.max(initial=0)))), dtype=np.float32)
    for k, c in enumerate(clouds):
        packed[k, :, : len(c)] = np.asarray(c, dtype=np.float32).reshape(-1, 3).T
    return packed, counts


def chamfer_matrix(
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray] | None = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> np.ndarray:
    """``(len(a), len(b))`` float64 matrix of CD between clouds ``(P, 3)`` (inf where one is empty).

    Without ``b``: the symmetric ``(len(a), len(a))`` matrix of ``a`` against itself, each pair
    computed once (the diagonal is 0, or inf for an empty cloud). ``progress`` wraps the
    iterable of kernel calls (a tqdm bar). Runs on as many threads as torch does (the process's
    share of the cores, :mod:`shapehandles.threads`), so it never oversubscribes them.
    """
    import torch

    pa, na = _packed(a)
    if b is None:
        ia, ib = np.triu_indices(len(a), k=1)
        pb, nb = pa, na
    else:
        pb, nb = _packed(b)
        ia, ib = (g.ravel() for g in np.meshgrid(np.arange(len(a)), np.arange(len(b)), indexing="ij"))
    values = np.empty(len(ia), dtype=np.float64)
    threads = torch.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    starts = range(0, len(ia), _PAIRS_PER_CALL)
    try:
        for s in progress(starts) if progress else starts:
            e = s + _PAIRS_PER_CALL
            _chamfer_pairs(pa, na, pb, nb, ia[s:e], ib[s:e], values[s:e])
    finally:  # numba's OpenMP layer starts the OpenMP runtime torch shares with all its threads: give torch its count back
        torch.set_num_threads(threads)
    if b is not None:
        return values.reshape(len(a), len(b))
    out = np.zeros((len(a), len(a)))
    np.fill_diagonal(out, np.where(na == 0, np.inf, 0.0))
    out[ia, ib] = values
    out[ib, ia] = values
    return out


def mmd(d_rs: np.ndarray) -> float:
    """MMD-CD from the ``(|R|, |S|)`` CD matrix: mean over references of the nearest sample's CD."""
    return float(d_rs.min(axis=1).mean())


def coverage(d_rs: np.ndarray) -> float:
    """COV-CD from the ``(|R|, |S|)`` CD matrix: fraction of references nearest to some sample
    (a sample equally near several covers all of them; a sample at inf from all covers none)."""
    nearest = d_rs.min(axis=0)
    covered = (d_rs == nearest[None, :]) & np.isfinite(nearest)[None, :]
    return float(covered.any(axis=1).mean())


def nna(d_ss: np.ndarray, d_rr: np.ndarray, d_sr: np.ndarray) -> float:
    """1-NNA-CD from the CD matrices within S, within R and between them ``(|S|, |R|)``.

    Leave-one-out: each cloud is labelled by its nearest other cloud in S ∪ R. Ties split (the
    fraction of the tied neighbours with the cloud's own label); a cloud with no finite
    neighbour counts as told apart (correct).
    """
    full = np.block([[d_ss, d_sr], [d_sr.T, d_rr]]).astype(np.float64)
    np.fill_diagonal(full, np.inf)
    labels = np.r_[np.zeros(len(d_ss), bool), np.ones(len(d_rr), bool)]
    nearest = full.min(axis=1)
    tied = full == nearest[:, None]
    same = (tied & (labels[None, :] == labels[:, None])).sum(axis=1) / np.maximum(tied.sum(axis=1), 1)
    return float(np.where(np.isfinite(nearest), same, 1.0).mean())


def sample_scores(d_ss: np.ndarray, d_rr: np.ndarray, d_sr: np.ndarray) -> dict[str, float]:
    """``mmd_cd``, ``cov_cd`` and ``nna_cd`` from the three CD matrices (see :func:`nna`)."""
    return {"mmd_cd": mmd(d_sr.T), "cov_cd": coverage(d_sr.T), "nna_cd": nna(d_ss, d_rr, d_sr)}


def spectrum(cov: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric ``(Z, Z)`` covariance, descending (round-off negatives set to 0)."""
    return np.clip(np.linalg.eigvalsh(np.asarray(cov, dtype=np.float64))[::-1], 0.0, None)


def code_spectrum(codes: np.ndarray) -> np.ndarray:
    """Eigenvalues (descending) of the sample covariance of codes ``(n, Z)``, n >= 2."""
    return spectrum(np.cov(np.asarray(codes, dtype=np.float64), rowvar=False))


def spectrum_summary(eigenvalues: np.ndarray) -> dict[str, float | int]:
    """How a covariance spreads its variance: ``trace_per_dim``, ``median``, ``dims_90`` / ``dims_99``
    (the fewest eigenvalues holding 90 % / 99 % of the trace) and ``effective_rank`` (Roy and
    Vetterli 2007: exp of the entropy of the normalised eigenvalues; Z for an isotropic one)."""
    ev = np.sort(np.asarray(eigenvalues, dtype=np.float64))[::-1]
    total = ev.sum()
    if not total > 0:
        return {"trace_per_dim": 0.0, "median": 0.0, "dims_90": 0, "dims_99": 0, "effective_rank": 0.0}
    share = np.cumsum(ev) / total
    p = ev[ev > 0] / total
    return {
        "trace_per_dim": float(total / len(ev)),
        "median": float(np.median(ev)),
        "dims_90": int(np.searchsorted(share, 0.90 - 1e-12) + 1),
        "dims_99": int(np.searchsorted(share, 0.99 - 1e-12) + 1),
        "effective_rank": float(np.exp(-(p * np.log(p)).sum())),
    }
