"""The unsupervised parsers' loss: a shape's points against the union of generated primitives.

No handle supervision: the target is the point cloud ``X (B, P, 3)`` alone, the prediction
``N`` primitives ``(B, N, D)`` (cuboids or superquadrics) with existence ``e (B, N)``. After
Tulsiani et al. 2017 and Paschalidou et al. 2019; the equations and where we depart from the
papers are in docs/training.md ("Unsupervised parsers"). Three terms, averaged over the batch:

* ``points_to_primitives``: per point, the expected squared distance to the surface of the
  nearest *existing* primitive (existence as independent Bernoullis), plus
  :data:`EMPTY_COST` times the probability that none exists;
* ``primitives_to_points``: each primitive's area-weighted surface samples to their nearest
  point, weighted by its existence, averaged over the ``N`` primitives;
* ``parsimony``: ``max(1 - sum_k e_k, 0) + beta sqrt(sum_k e_k)``.
"""

from __future__ import annotations

import torch

from shapehandles.errors import ShapeHandlesError
from shapehandles.handles import HandleType
from shapehandles.kernels import surface
from shapehandles.losses import coverage_weights

EMPTY_COST = 4.0
"""What a point pays when no primitive exists: the squared diameter of the canonical frame's
unit ball, which bounds every point's squared distance to any primitive fitted inside it."""


def points_to_primitives(points: torch.Tensor, params: torch.Tensor, existence: torch.Tensor,
                         handle_type: HandleType) -> torch.Tensor:
    """``mean_i E[min_{k exists} d_k(x_i)^2]``, ``d_k`` the distance to primitive ``k``'s surface.

    ``d_k = |signed distance|``: exact for cuboids, the radial distance (an upper bound) for
    superquadrics. The expectation sorts the primitives by distance per point and weighs the
    ``r``-th nearest by ``e_r prod_{s<r} (1 - e_s)`` (:func:`shapehandles.losses.coverage_weights`);
    the remaining mass ``prod_k (1 - e_k)`` pays :data:`EMPTY_COST`.
    """
    d = handle_type.signed_distance(points[:, None], params).square()  # (B, N, P)
    sd, w = coverage_weights(d, existence)  # (B, P, N)
    none = torch.prod(1.0 - existence, dim=1)  # (B,)
    return ((sd * w).sum(-1) + EMPTY_COST * none[:, None]).mean()


def primitives_to_points(points: torch.Tensor, params: torch.Tensor, existence: torch.Tensor,
                         handle_type: HandleType, per_face: int, generator: torch.Generator | None = None
                         ) -> torch.Tensor:
    """``1/N sum_k e_k sum_j w_kj min_i ||y_kj - x_i||^2``, batch mean.

    ``y_kj`` are ``6 per_face`` reparameterised samples on primitive ``k``'s surface
    (:mod:`shapehandles.kernels.surface`, the same cube points ``u`` for every primitive, drawn
    from ``generator``), ``w_kj`` their area weights (summing to 1 per primitive).
    """
    u = surface.unit_cube_surface(per_face, generator, dtype=points.dtype, device=points.device)
    y = sampler(handle_type)(params, u)  # (B, N, S, 3)
    B, N, S, _ = y.shape
    flat = y.reshape(B, N * S, 3)
    with torch.no_grad():  # which point is nearest; the distance to it carries the gradient (exactly)
        # argmin_i ||y - x_i||^2 = argmin_i (|x_i|^2 - 2 y.x_i): one (B, N S, P) buffer
        idx = torch.baddbmm(points.square().sum(-1)[:, None, :], flat, points.transpose(1, 2), alpha=-2.0).argmin(-1)
    target = points.gather(1, idx[..., None].expand(-1, -1, 3))
    nearest = (flat - target).square().sum(-1).reshape(B, N, S)
    w = surface.face_weights(params[..., 3:6], per_face)
    return (existence * (w * nearest).sum(-1)).mean()


def parsimony(existence: torch.Tensor, beta: float) -> torch.Tensor:
    """Paschalidou's sparsity term ``max(1 - sum_k e_k, 0) + beta sqrt(sum_k e_k)``, batch mean:
    at least one primitive expected, few preferred (``beta``)."""
    total = existence.sum(dim=1)
    return ((1.0 - total).clamp_min(0.0) + beta * total.clamp_min(1e-6).sqrt()).mean()


def sampler(handle_type: HandleType):
    """The handle type's surface sampler, or one clear error for a type that has none."""
    try:
        return surface.SAMPLERS[handle_type.name]
    except KeyError:
        raise ShapeHandlesError(
            f"the unsupervised loss has no surface sampler for {handle_type.name!r} handles;"
            f" use {' or '.join(surface.SAMPLERS)}"
        ) from None


def unsupervised_terms(points: torch.Tensor, params: torch.Tensor, existence: torch.Tensor,
                       handle_type: HandleType, per_face: int, beta: float,
                       generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """The three terms by name (their sum is the training loss), all fp32 scalars."""
    points, params, existence = points.float(), params.float(), existence.float()
    return {
        "points_to_primitives": points_to_primitives(points, params, existence, handle_type),
        "primitives_to_points": primitives_to_points(points, params, existence, handle_type, per_face, generator),
        "parsimony": parsimony(existence, beta),
    }
