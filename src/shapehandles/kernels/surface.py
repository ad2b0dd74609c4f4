"""Differentiable (reparameterised) surface samples of cuboids and superquadrics.

A sample is a fixed point ``u`` on the surface of the cube ``[-1, 1]^3``, drawn without
gradients, mapped by the primitive's parameters onto its surface, so gradients reach every
parameter through the map (the reparameterisation trick):

* cuboid: ``y = c + R (l * u)``;
* superquadric: ``u`` is first moved along its ray onto the unit superquadric (half-extents
  1, the primitive's exponents), ``u F1(u)^(-e1/2)`` (``F1`` its inside-outside function,
  homogeneous of degree ``2 / e1``), then placed as a cuboid's local point.

:func:`face_weights` gives each sample its share of the box's area, so a weighted mean over
the samples estimates the mean over the cuboid's surface whatever its proportions (for a
superquadric it is the area share of its bounding box's face, exact only towards ``e -> 0``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels import cuboid, superquadric
from shapehandles.kernels.xp import torch

if TYPE_CHECKING:
    import torch  # noqa: F811 - for annotations; at run time the lazy module

_AREA_EPS = 1e-6  # keeps the weights of a degenerate (zero-area) box finite and defined


def unit_cube_surface(per_face: int, generator=None, dtype=None, device=None) -> torch.Tensor:
    """``(6 per_face, 3)`` points uniform on each face of ``[-1, 1]^3``; face ``f`` (order
    ``+x, -x, +y, -y, +z, -z``) holds rows ``f per_face .. (f + 1) per_face - 1``."""
    uv = 2.0 * torch.rand(6, per_face, 2, generator=generator, dtype=dtype, device=device) - 1.0
    faces = []
    for f in range(6):
        axis, sign = divmod(f, 2)
        fixed = torch.full((per_face, 1), -1.0 if sign else 1.0, dtype=uv.dtype, device=uv.device)
        cols = [uv[f, :, 0:1], uv[f, :, 1:2]]
        cols.insert(axis, fixed)
        faces.append(torch.cat(cols, dim=-1))
    return torch.cat(faces, dim=0)


def face_weights(half: torch.Tensor, per_face: int) -> torch.Tensor:
    """Area weights ``(..., 6 per_face)`` summing to 1 for half-extents ``(..., 3)``: a sample on a
    face normal to axis ``a`` weighs that face's area (the product of the other two half-extents)."""
    h = half.clamp_min(0.0)
    area = torch.stack([h[..., 1] * h[..., 2], h[..., 0] * h[..., 2], h[..., 0] * h[..., 1]], dim=-1) + _AREA_EPS
    per = (area / area.sum(-1, keepdim=True)).repeat_interleave(2, dim=-1) / (2 * per_face)  # (..., 6)
    return per.repeat_interleave(per_face, dim=-1)


def _place(params: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """Local box points ``(..., S, 3)`` to world: ``c + R local``."""
    c, _, R = cuboid.split(params[..., :12])
    return c[..., None, :] + torch.einsum("...ij,...sj->...si", R, local)


def cuboid_surface(params: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Cuboid surface points ``(..., S, 3)`` for params ``(..., 12)`` and cube-surface points ``u (S, 3)``."""
    return _place(params, params[..., None, 3:6] * u)


def superquadric_surface(params: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Superquadric surface points ``(..., S, 3)`` for params ``(..., 14)`` and ``u (S, 3)``.

    ``u`` has a coordinate of magnitude 1, so ``F1(u)`` is bounded away from 0 and infinity and
    value and gradients stay finite at zero half-extents; the exponents are clamped as in
    :mod:`shapehandles.kernels.superquadric`.
    """
    unit = torch.cat([params[..., :3], torch.ones_like(params[..., 3:6]), params[..., 6:]], dim=-1)
    e1 = superquadric.exponents(params)[0].clamp_min(superquadric._MIN_E)
    scale = torch.exp(-0.5 * e1[..., None] * superquadric.log_inside_outside(u, unit))  # (..., S)
    return _place(params, params[..., None, 3:6] * (u * scale[..., None]))


# The handle types that have a surface sampler, by registry name (the unsupervised loss's types).
SAMPLERS = {"cuboid": cuboid_surface, "superquadric": superquadric_surface}
