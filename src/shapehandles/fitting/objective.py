"""The differentiable objective of the joint refinement.

It is written in the handle type's free variables (``HandleType.to_free``: centre, log
half-extents, the 6D rotation, and for superquadrics ``t`` with ``e = 0.1 + 1.8 sigmoid(t)``,
always inside ``(0, 2]``). The union's signed distance is the minimum of the primitives' (the
handle type's ``signed_distance``: exact for boxes, radial for superquadrics). The objective is

* occupancy agreement: binary cross-entropy between the soft inside ``sigmoid(-d / tau)`` of the
  union and the mesh's occupancy at labelled points (``tau`` anneals, so the boundary sharpens);
* surface distance: the mean ``|d|`` of the union at points on the mesh, times ``surface_weight``,
  which pulls a primitive's surface onto thin parts that the labelled points barely sample.

The reverse side (primitive surfaces onto the mesh) is left to the occupancy term: a primitive
surface away from the mesh leaves labelled points on the wrong side.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from shapehandles.handles import HandleType


def union_distance(ht: HandleType, params: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Signed distance ``(P,)`` of the union of ``params (K, D)`` at ``points (P, 3)``."""
    return ht.signed_distance(points[None], params).min(dim=0).values


def objective(
    ht: HandleType,
    params: torch.Tensor,
    points: torch.Tensor,
    inside: torch.Tensor,
    surface: torch.Tensor,
    tau: float,
    surface_weight: float,
) -> torch.Tensor:
    """Occupancy cross-entropy at ``points`` (labels ``inside``, float) plus the weighted surface distance."""
    occ = F.binary_cross_entropy_with_logits(-union_distance(ht, params, points) / tau, inside)
    return occ + surface_weight * union_distance(ht, params, surface).abs().mean()
