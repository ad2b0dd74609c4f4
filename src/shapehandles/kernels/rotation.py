"""The continuous 6D rotation representation of Zhou et al. (CVPR 2019).

Convention (tested): Gram-Schmidt on ``r1, r2`` gives ``b1, b2``; ``b3 = b1 x b2``; the
**columns** of ``R = [b1 b2 b3]`` are the box axes in world coordinates, so a world point
``p`` has local coordinates ``q = R^T (p - c)``. (pytorch3d stacks them as rows instead.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels.safe import safe_norm
from shapehandles.kernels.xp import namespace

if TYPE_CHECKING:
    import torch

_EPS = 1e-8


def _normalize(v: torch.Tensor, fallback: torch.Tensor) -> torch.Tensor:
    xp = namespace(v)
    n = safe_norm(v, keepdim=True)
    ok = n > _EPS
    return xp.where(ok, v / xp.where(ok, n, xp.ones_like(n)), xp.expand_as(fallback, v))


def rotation_6d_to_matrix(r1: torch.Tensor, r2: torch.Tensor) -> torch.Tensor:
    """``(..., 3), (..., 3) -> (..., 3, 3)`` rotation matrices with columns ``b1, b2, b3``.

    Degenerate inputs stay finite: a zero ``r1`` falls back to the x axis, and an ``r2``
    parallel to ``r1`` falls back to a fixed axis perpendicular to ``b1``. Tensors or numpy arrays.
    """
    xp = namespace(r1)
    ex = xp.const([1.0, 0.0, 0.0], r1)
    b1 = _normalize(r1, ex)
    u = r2 - xp.sum(b1 * r2, -1, keepdim=True) * b1
    # Perpendicular fallback for r2 parallel to r1: b1 x (x or y axis, whichever is less aligned).
    ey = xp.const([0.0, 1.0, 0.0], r1)
    axis = xp.where(xp.abs(b1[..., :1]) < 0.9, xp.expand_as(ex, b1), xp.expand_as(ey, b1))
    alt = xp.cross(b1, axis)
    alt = alt / xp.clamp_min(safe_norm(alt, keepdim=True), _EPS)
    un = safe_norm(u, keepdim=True)
    ok = un > 1e-6 * xp.clamp_min(safe_norm(r2, keepdim=True), _EPS)
    b2 = xp.where(ok, u / xp.where(ok, un, xp.ones_like(un)), alt)
    b3 = xp.cross(b1, b2)
    return xp.stack([b1, b2, b3], -1)


def matrix_to_rotation_6d(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`rotation_6d_to_matrix`: the first two columns of ``R``."""
    return R[..., :, 0], R[..., :, 1]
