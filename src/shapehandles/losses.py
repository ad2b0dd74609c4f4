"""Set losses between generated and target handle sets (paper eq. 1, 3, 4) and the VAE regulariser.

All functions take a precomputed pairwise matrix ``dist (B, K, M)`` between the ``K``
generated and the ``M`` target handles (the distance-field similarity or, for the ablation,
L2 on parameters; see :func:`pairwise`), existence probabilities ``e (B, K)`` and a target
mask ``target_mask (B, M)`` (True = real handle) so that sets of different sizes share a
batch. Sums run over handles as in the paper; the result is averaged over the batch.

The backend (:mod:`shapehandles.loss_kinds`) is chosen here and only here: :func:`embed`,
:func:`pairwise` and :func:`reconstruction_terms` take it, with the one default
``DEFAULT_BACKEND`` that the training config shares.
"""

from __future__ import annotations

import torch

from shapehandles.fused import fields, set_losses
from shapehandles.handles import HandleType
from shapehandles.kernels.similarity import pairwise_l2, pairwise_sq_dist
from shapehandles.loss_kinds import (
    BACKENDS, COVERAGES, DEFAULT_BACKEND, REGULARISERS, Backend, Coverage, Regulariser, Similarity,
)

_BIG = 1e6


def resolve_backend(backend: Backend, *tensors: torch.Tensor | None) -> Backend:
    """The backend that runs for these tensors: ``"auto"`` is ``"numba"`` on the CPU; ``numba``
    and ``fused`` are CPU kernels, so off the CPU every backend is ``"torch"``."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
    if any(t is not None and t.device.type != "cpu" for t in tensors):
        return "torch"
    return "numba" if backend == "auto" else backend


def embed(
    params: torch.Tensor, probes: torch.Tensor, handle_type: HandleType, backend: Backend = DEFAULT_BACKEND
) -> torch.Tensor:
    """Distance-field embedding ``(..., D) -> (..., P)``: the handle's ``distance`` at each probe.

    A non-torch backend takes the handle type's numba field (``handle_type.fused_field``) where
    it has one and the probes are shared ``(P, 3)``; otherwise, and for ``"torch"``, the
    type's torch ``distance``.
    """
    probes = probes.to(params.dtype)
    name = handle_type.fused_field
    if name is not None and resolve_backend(backend, params, probes) != "torch" and fields.applies(probes, params):
        return fields.field(name, probes, params)
    return handle_type.distance(probes, params)


def pairwise(
    pred: torch.Tensor,
    target: torch.Tensor,
    handle_type: HandleType,
    probes: torch.Tensor,
    kind: Similarity = "field",
    backend: Backend = DEFAULT_BACKEND,
) -> torch.Tensor:
    """``(B, K, D), (B, M, D) -> (B, K, M)``: the paper's ``D`` (``"field"``) or parameter L2 (``"l2"``).

    ``D`` is :func:`~shapehandles.kernels.similarity.pairwise_sq_dist` between the two :func:`embed` results.
    """
    if kind == "field":
        return pairwise_sq_dist(embed(pred, probes, handle_type, backend), embed(target, probes, handle_type, backend))
    if kind == "l2":
        return pairwise_l2(pred, target)
    raise ValueError(f"unknown similarity {kind!r}; use 'field' or 'l2'")


def _full_mask(dist: torch.Tensor, target_mask: torch.Tensor | None) -> torch.Tensor:
    if target_mask is None:
        return torch.ones(dist.shape[0], dist.shape[2], dtype=torch.bool, device=dist.device)
    return target_mask.to(torch.bool)


def chamfer(dist: torch.Tensor, target_mask: torch.Tensor | None = None) -> torch.Tensor:
    """Asymmetric Chamfer ``Ch(A, B) = 1/|A| sum_a min_b D(a, b)`` with ``A`` the rows (eq. 1)."""
    m = _full_mask(dist, target_mask)
    d = dist.masked_fill(~m[:, None, :], _BIG)
    return d.min(dim=2).values.mean(dim=1).mean()


def precision(dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None) -> torch.Tensor:
    """``P(z, S) = sum_i e_i min_s D(g_i, s)`` (eq. 3): existence-weighted accuracy."""
    m = _full_mask(dist, target_mask)
    d = dist.masked_fill(~m[:, None, :], _BIG).min(dim=2).values
    return (existence * d).sum(dim=1).mean()


def coverage_weights(dist: torch.Tensor, existence: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per target, generated handles sorted by ``D`` ascending and their weights.

    Returns ``(sorted_dist (B, M, K), weight (B, M, K))`` with
    ``weight_i = e_i prod_{j<i} (1 - e_j)`` in sorted order (eq. 4).
    """
    d = dist.transpose(1, 2)  # (B, M, K)
    sd, order = d.sort(dim=2)
    e = existence[:, None, :].expand_as(d).gather(2, order)
    survive = torch.cumprod(1.0 - e, dim=2)
    before = torch.cat([torch.ones_like(survive[..., :1]), survive[..., :-1]], dim=2)
    return sd, e * before


def coverage(
    dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None, reading: Coverage = "paper"
) -> torch.Tensor:
    """``C(z, S) = sum_s sum_i D(g^s_i, s) e^s_i prod_{j<i}(1 - e^s_j)`` (eq. 4).

    ``reading="uncovered-cost"`` adds ``sum_s prod_j (1 - e_j) max_i D(g_i, s)``: the chance
    that no generated handle exists pays the target's distance to the farthest one (a constant,
    no gradient), the smallest cost under which a handle's existence never raises ``C``
    (docs/training.md, "Coverage readings"). With every ``e_j = 1`` the two readings agree.
    """
    if reading not in COVERAGES:
        raise ValueError(f"unknown coverage reading {reading!r}; use one of {', '.join(COVERAGES)}")
    m = _full_mask(dist, target_mask)
    sd, w = coverage_weights(dist, existence)
    per_target = (sd * w).sum(dim=2)
    if reading == "uncovered-cost":
        none_exist = torch.prod(1.0 - existence, dim=1, keepdim=True)  # (B, 1): the same for every target
        per_target = per_target + none_exist * sd[..., -1].detach()
    return (per_target * m).sum(dim=1).mean()


def reconstruction_terms(
    pred: torch.Tensor,
    existence: torch.Tensor,
    target: torch.Tensor,
    handle_type: HandleType,
    probes: torch.Tensor,
    target_mask: torch.Tensor | None = None,
    kind: Similarity = "field",
    backend: Backend = DEFAULT_BACKEND,
    reading: Coverage = "paper",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Precision and coverage ``(P, C)`` (eq. 3, 4) between generated ``(B, K, D)`` and target
    ``(B, M, D)`` handle parameters, ``D`` the similarity ``kind``, by ``backend``; ``reading``
    as in :func:`coverage`.

    ``"fused"`` runs the kernels of :mod:`shapehandles.fused.set_losses` (the same values and
    gradients as the tensor functions above up to float32 rounding, several times faster), from
    the parameters where the handle type has a numba field, else from :func:`pairwise`'s ``D``;
    the other backends are :func:`pairwise` (see :func:`embed`) and the tensor functions.
    """
    backend = resolve_backend(backend, pred, existence, target, probes, target_mask)
    fused = backend == "fused"
    inputs = (handle_type, pred, existence, target, probes, target_mask)
    if fused and kind == "field" and set_losses.field_applies(*inputs):
        return set_losses.field_terms(*inputs, reading=reading)
    dist = pairwise(pred, target, handle_type, probes, kind, backend)
    if fused and set_losses.set_applies(dist, existence, target_mask):
        return set_losses.set_terms(dist, existence, target_mask, reading)
    return precision(dist, existence, target_mask), coverage(dist, existence, target_mask, reading)


def reconstruction(dist: torch.Tensor, existence: torch.Tensor, target_mask: torch.Tensor | None = None) -> torch.Tensor:
    """``L_rec = P + C`` (eq. 5)."""
    return precision(dist, existence, target_mask) + coverage(dist, existence, target_mask)


def vae_regulariser(
    z: torch.Tensor, c: float = 0.01, generator: torch.Generator | None = None, form: Regulariser = "unbiased"
) -> torch.Tensor:
    """Moment-matching regulariser of the VAE (paper Sec. 4.4, after Gadelha et al. 2018).

    The paper writes ``||cov(Q(x) + delta)||_F + E[Q(x)]`` with ``delta ~ N(0, cI)``. Read
    literally, the first term would shrink the codes to a point and the second is a vector, so
    both forms pull the noisy codes ``x = z + delta`` toward zero mean and identity covariance,
    the reading under which sampling ``z ~ N(0, I)`` is meaningful. ``z`` is ``(B, Z)``, ``B >= 2``.

    * ``batch``: ``||cov_B(x) - I||_F + ||mean_B(z)||_2`` over the batch. A covariance of ``B``
      codes has rank ``B - 1``, so for ``B <= Z`` this is at least ``sqrt(Z - B + 1)`` (15 at the
      paper's 256-d codes and our batch of 32) and is lowest for codes in a ``B - 1``-dimensional
      subspace: it fights a code distribution that fills ``Z`` dimensions.
    * ``unbiased``: ``||E[x x^T] - I||_F^2 + ||E[x]||^2`` estimated without bias from the batch,
      with U-statistics over its pairs ``i != j``: ``tr(E[xx^T]^2) = E[(x_i . x_j)^2]``,
      ``tr E[xx^T] = E[|x_i|^2]`` and ``|E[x]|^2 = E[x_i . x_j]``. Its expectation is the
      population's mismatch, 0 exactly at ``N(0, I)`` moments, whatever ``B``; it is a squared
      norm (an unbiased estimate of a norm does not exist), so a single batch's value may be < 0.
    """
    if form not in REGULARISERS:
        raise ValueError(f"unknown regulariser {form!r}; use one of {', '.join(REGULARISERS)}")
    delta = torch.randn(z.shape, dtype=z.dtype, device=z.device, generator=generator) * (c**0.5)
    x = z + delta
    if form == "unbiased":
        b, dim = x.shape
        gram = x @ x.T
        pairs = ~torch.eye(b, dtype=torch.bool, device=x.device)
        cross = gram[pairs]
        return (cross**2).mean() - 2 * gram.diagonal().mean() + dim + cross.mean()
    mu = x.mean(dim=0)
    xc = x - mu
    cov = xc.T @ xc / max(z.shape[0] - 1, 1)
    eye = torch.eye(z.shape[1], dtype=z.dtype, device=z.device)
    return torch.linalg.matrix_norm(cov - eye) + torch.linalg.vector_norm(z.mean(dim=0))
