"""Cuboid handles: 12 parameters ``c(3), l(3), r1(3), r2(3)`` (paper Sec. 3.1).

``c`` is the centre, ``l`` the half-extents along the box axes, ``r1, r2`` the 6D rotation
(see :mod:`shapehandles.kernels.rotation`). The signed distance is the paper's formula
``||(|q| - l)^+|| + min(max(|q| - l), 0)`` with ``q = R^T (p - c)``: exact outside, and
minus the distance to the nearest face inside.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels.rotation import rotation_6d_to_matrix
from shapehandles.kernels.safe import safe_norm
from shapehandles.kernels.xp import namespace, torch

if TYPE_CHECKING:
    import torch  # noqa: F811 - for annotations; at run time the lazy module

NUM_PARAMS = 12


def split(params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(..., 12) -> centre (..., 3), half-extents (..., 3), R (..., 3, 3)``."""
    return params[..., 0:3], params[..., 3:6], rotation_6d_to_matrix(params[..., 6:9], params[..., 9:12])


def to_local(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Local box coordinates ``q = R^T (p - c)``: points ``(..., P, 3)``, params ``(..., 12)`` (or numpy)."""
    c, _, R = split(params)
    d = points - c[..., None, :]
    # q_k = sum_i d_i R_ik  (R^T d for each point)
    return namespace(params).einsum("...pi,...ik->...pk", d, R)


def signed_distance(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Signed distance to the box surface (negative inside): ``(..., P, 3), (..., 12) -> (..., P)``.

    Pure torch, the reference of the numba field (:mod:`shapehandles.fused.fields`, ``"box"``).
    """
    q = to_local(points, params)
    l = params[..., None, 3:6]
    d = q.abs() - l
    outside = safe_norm(d.clamp_min(0.0))
    inside = d.max(dim=-1).values.clamp_max(0.0)
    return outside + inside


def inside(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Boolean occupancy of the closed box (tensors or numpy arrays)."""
    xp = namespace(params)
    q = to_local(points, params)
    return xp.all(xp.abs(q) <= params[..., None, 3:6], -1)


def corners(params: torch.Tensor) -> torch.Tensor:
    """The 8 corners ``(..., 8, 3)`` in world coordinates, ordered by sign pattern (x fastest); or numpy."""
    xp = namespace(params)
    c, l, R = split(params)
    s = xp.const([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], params)
    local = s * l[..., None, :]
    return c[..., None, :] + xp.einsum("...ij,...pj->...pi", R, local)


def volume(params: torch.Tensor) -> torch.Tensor:
    """Box volume ``8 l_x l_y l_z``."""
    return 8.0 * params[..., 3:6].clamp_min(0.0).prod(dim=-1)


def from_raw(raw: torch.Tensor, min_half: float = 0.01, max_half: float = 1.0) -> torch.Tensor:
    """Map network outputs in the tanh range ``[-1, 1]`` to valid cuboid parameters.

    Centres stay in the canonical cube, half-extents map affinely into ``[min_half, max_half]``
    (always positive), and the rotation vectors pass through (Gram-Schmidt normalises them).
    """
    c = raw[..., 0:3]
    l = min_half + (max_half - min_half) * 0.5 * (raw[..., 3:6] + 1.0)
    return namespace(raw).cat([c, l, raw[..., 6:12]], dim=-1)


def to_raw(params: torch.Tensor, min_half: float = 0.01, max_half: float = 1.0) -> torch.Tensor:
    """Approximate inverse of :func:`from_raw` (for initialising or encoding); rotations normalised."""
    c, l, R = split(params)
    lr = 2.0 * (l - min_half) / (max_half - min_half) - 1.0
    return torch.cat([c, lr.clamp(-1, 1), R[..., :, 0], R[..., :, 1]], dim=-1)
