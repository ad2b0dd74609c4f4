"""Superquadric handles: 14 parameters ``c(3), l(3), r1(3), r2(3), e1, e2``.

The first 12 are laid out as a cuboid's (:mod:`shapehandles.kernels.cuboid`): centre,
half-extents along the axes, 6D rotation, local coordinates ``q = R^T (p - c)``. ``e1`` is
the shape exponent along local z (latitude), ``e2`` the one in the local xy plane
(longitude); ``e = 1`` is round, ``e -> 0`` a box, ``e1 = e2 = 2`` an octahedron.
The inside-outside function is

    ``F(q) = (|qx/lx|^(2/e2) + |qy/ly|^(2/e2))^(e2/e1) + |qz/lz|^(2/e1)``,

evaluated in log space since ``e = 0.1`` raises to the 20th power (float32 overflows). The
signed distance is the *radial* one, ``|q| - rho(u)`` with ``u = q / |q|`` and
``rho(u) = F(u)^(-e1/2)`` the distance from the centre to the surface along ``u``
(``F`` is homogeneous of degree ``2/e1``): exact for spheres and along the axes, its sign
is the inside test, and ``|d|`` is never below the Euclidean distance to the surface.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels import cuboid
from shapehandles.kernels.safe import safe_norm
from shapehandles.kernels.xp import namespace, torch

if TYPE_CHECKING:
    import torch  # noqa: F811 - for annotations; at run time the lazy module

NUM_PARAMS = 14
_TINY = 1e-20  # keeps log((q/l)^2) finite (with finite gradients) where a coordinate is 0
_MIN_HALF = 1e-6  # a zero half-extent divides by this instead (float32 (q/l)^2 stays finite)
_EPS = 1e-9  # below this |q| the ray direction is undefined; a fixed axis stands in
_MIN_E = 1e-2  # exponents are clamped here, so that an all-zero row (batch padding) stays finite


def exponents(params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., 14) -> e1 (...), e2 (...)``."""
    return params[..., 12], params[..., 13]


def to_local(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Local coordinates ``q = R^T (p - c)``, as for cuboids: ``(..., P, 3), (..., 14) -> (..., P, 3)``."""
    return cuboid.to_local(points, params[..., :12])


def log_inside_outside(q: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """``log F(q)`` at local points ``q (..., P, 3)`` -> ``(..., P)`` (a logaddexp of log powers; or numpy)."""
    xp = namespace(params)
    l = xp.clamp_min(params[..., None, 3:6], _MIN_HALF)
    e1, e2 = (xp.clamp_min(e[..., None], _MIN_E) for e in exponents(params))
    a = xp.log(xp.square(q / l) + _TINY)  # log (q_i / l_i)^2
    xy = xp.logaddexp(a[..., 0] / e2, a[..., 1] / e2)
    return xp.logaddexp(xy * (e2 / e1), a[..., 2] / e1)


def inside_outside(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """``F`` at world points: below 1 inside, 1 on the surface, above 1 outside."""
    return torch.exp(log_inside_outside(to_local(points, params), params))


def inside(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Boolean occupancy of the closed superquadric, ``F <= 1`` (tensors or numpy arrays)."""
    return log_inside_outside(to_local(points, params), params) <= 0.0


def signed_distance(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Radial signed distance ``|q| - rho(q / |q|)`` (negative inside): ``(..., P, 3), (..., 14) -> (..., P)``.

    At ``|q| ~ 0`` the direction is the local x axis, so value and gradients stay finite.
    """
    q = to_local(points, params)
    n = safe_norm(q, keepdim=True)
    ok = n > _EPS
    axis = torch.tensor([1.0, 0.0, 0.0], dtype=q.dtype, device=q.device)
    u = torch.where(ok, q / torch.where(ok, n, torch.ones_like(n)), axis.expand_as(q))
    rho = torch.exp(-0.5 * exponents(params)[0][..., None].clamp_min(_MIN_E) * log_inside_outside(u, params))
    return n[..., 0] - rho


def volume(params: torch.Tensor) -> torch.Tensor:
    """Closed-form volume ``2 lx ly lz e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2)`` (B the beta function)."""
    e1, e2 = exponents(params)
    size = params[..., 3:6].clamp_min(0.0).prod(dim=-1)
    return 2.0 * size * e1 * e2 * torch.exp(_log_beta(e1 / 2 + 1, e1) + _log_beta(e2 / 2, e2 / 2))


def _log_beta(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)


def from_raw(
    raw: torch.Tensor, min_half: float = 0.01, max_half: float = 1.0, min_e: float = 0.1, max_e: float = 1.9
) -> torch.Tensor:
    """Map tanh-range outputs ``(..., 14)`` to valid parameters.

    The first 12 as :func:`shapehandles.kernels.cuboid.from_raw`; the exponents map affinely
    into ``[min_e, max_e]``, inside the convex range ``(0, 2]``.
    """
    e = min_e + (max_e - min_e) * 0.5 * (raw[..., 12:14] + 1.0)
    return namespace(raw).cat([cuboid.from_raw(raw[..., :12], min_half, max_half), e], dim=-1)


def to_raw(
    params: torch.Tensor, min_half: float = 0.01, max_half: float = 1.0, min_e: float = 0.1, max_e: float = 1.9
) -> torch.Tensor:
    """Approximate inverse of :func:`from_raw` (rotation normalised, values clamped to its range)."""
    er = 2.0 * (params[..., 12:14] - min_e) / (max_e - min_e) - 1.0
    return torch.cat([cuboid.to_raw(params[..., :12], min_half, max_half), er.clamp(-1, 1)], dim=-1)


def from_cuboid(params: torch.Tensor, e: float = 0.1) -> torch.Tensor:
    """Box-like superquadrics ``(..., 14)`` from cuboids ``(..., 12)`` (both exponents ``e``), e.g. for supervision."""
    return torch.cat([params, torch.full_like(params[..., :2], e)], dim=-1)
