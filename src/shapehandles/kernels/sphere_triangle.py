"""Sphere-triangle handles: 12 parameters ``r1, r2, r3, c1(3), c2(3), c3(3)`` (paper Sec. 3.1).

A sphere-triangle is the convex hull of three balls (a sphere-edge repeats one sphere).
Two distances live here:

* :func:`sphere_distance` - the paper's *similarity* distance ``min_i(||p - c_i|| - r_i)``,
  to the surfaces of the three spheres only (enough to identify the handle);
* :func:`signed_distance` - the exact distance to the whole *volume*, the hull of the balls,
  which is the union of the balls with linearly interpolated centres and radii, so
  ``d(p) = min_{lambda in simplex} ||p - c(lambda)|| - r(lambda)``. The function is convex in
  ``lambda``; we find its minimiser in closed form (the hull's two tangent planes, else the
  three round-cone edges) and, by the envelope theorem, differentiate the value at a
  detached minimiser, which keeps gradients exact and finite. Exact outside; inside it is
  negative (a lower bound on the depth), so the sign is an exact inside test.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels.safe import safe_norm
from shapehandles.kernels.xp import namespace, torch

if TYPE_CHECKING:
    import torch  # noqa: F811 - for annotations; at run time the lazy module

NUM_PARAMS = 12
_EDGES = ((0, 1), (1, 2), (0, 2))  # the three sides of a sphere-triangle
_EPS = 1e-10


def split(params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., 12) -> radii (..., 3), centres (..., 3, 3)`` (centre ``i`` is ``[..., i, :]``)."""
    return params[..., 0:3], params[..., 3:12].reshape(*params.shape[:-1], 3, 3)


def sphere_distance(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """The paper's similarity distance ``min_i(||p - c_i|| - r_i)``: ``(..., P, 3) -> (..., P)``.

    Pure torch, the reference of the numba field (:mod:`shapehandles.fused.fields`, ``"spheres"``).
    """
    r, c = split(params)
    d = safe_norm(points[..., :, None, :] - c[..., None, :, :]) - r[..., None, :]
    return d.min(dim=-1).values


def _edge_param(q: torch.Tensor, d: torch.Tensor, dr: torch.Tensor) -> torch.Tensor:
    """Minimiser ``t in [0, 1]`` of ``||q - t d|| - t dr`` (round cone), without gradients.

    ``q`` is ``(..., P, 3)`` (point minus the first centre), ``d`` ``(..., 1, 3)`` and ``dr``
    ``(..., 1)`` the centre and radius differences along the edge.
    """
    xp = namespace(q)
    L = safe_norm(d)  # (..., 1)
    Ls = xp.clamp_min(L, _EPS)
    a = xp.sum(q * d, -1) / Ls  # axial coordinate
    h = xp.sqrt(xp.clamp_min(xp.sum(q * q, -1) - a * a, 0.0))  # distance from the axis
    k = dr / Ls
    cone = xp.abs(k) < 1.0 - 1e-9
    kk = xp.clamp(k, -1.0 + 1e-9, 1.0 - 1e-9)
    s = a + kk * h / xp.sqrt(1.0 - kk * kk)
    t = xp.clamp(s / Ls, 0.0, 1.0)
    # One ball contains the other (|dr| >= L, including coincident centres): the bigger ball.
    t_ball = xp.expand_as(xp.astype(dr > 0, q), t)
    return xp.where(cone & (L > _EPS), t, t_ball)


def _edge_value(points: torch.Tensor, ca: torch.Tensor, cb: torch.Tensor, ra: torch.Tensor, rb: torch.Tensor):
    """Signed distance to the round cone hull of balls ``(ca, ra)`` and ``(cb, rb)``."""
    ca_, cb_ = ca[..., None, :], cb[..., None, :]
    ra_, rb_ = ra[..., None], rb[..., None]
    with namespace(points).no_grad():
        t = _edge_param(points - ca_, cb_ - ca_, rb_ - ra_)
    centre = ca_ + t[..., None] * (cb_ - ca_)
    return safe_norm(points - centre) - (ra_ + t * (rb_ - ra_))


def _face_lambda(points: torch.Tensor, r: torch.Tensor, c: torch.Tensor):
    """Barycentric minimiser on the hull's tangent plane facing each point, or invalid.

    Returns ``(lam (..., P, 3), valid (..., P))`` without gradients.
    """
    xp = namespace(points)
    c1, c2, c3 = c[..., 0, :], c[..., 1, :], c[..., 2, :]
    e1, e2 = c2 - c1, c3 - c1
    dr1, dr2 = r[..., 1] - r[..., 0], r[..., 2] - r[..., 0]
    g11, g12, g22 = xp.sum(e1 * e1, -1), xp.sum(e1 * e2, -1), xp.sum(e2 * e2, -1)
    det = g11 * g22 - g12 * g12
    scale = xp.clamp_min(g11 * g22, _EPS)
    tri_ok = det > 1e-9 * scale
    det_s = xp.where(tri_ok, det, xp.ones_like(det))
    # In-plane part of the tangent-plane normal: n.e1 = -dr1, n.e2 = -dr2.
    alpha = (g22 * (-dr1) - g12 * (-dr2)) / det_s
    beta = (g11 * (-dr2) - g12 * (-dr1)) / det_s
    m = alpha[..., None] * e1 + beta[..., None] * e2
    m2 = xp.sum(m * m, -1)
    N = xp.cross(e1, e2)
    N = N / xp.clamp_min(safe_norm(N, keepdim=True), _EPS)
    gamma_abs = xp.sqrt(xp.clamp_min(1.0 - m2, 0.0))
    ok = tri_ok & (m2 < 1.0 - 1e-9)
    rel = points - c1[..., None, :]
    s0 = xp.sum(rel * N[..., None, :], -1)
    sign = xp.astype(xp.where(s0 >= 0, 1.0, -1.0), points)
    gamma = sign * gamma_abs[..., None]
    n = m[..., None, :] + gamma[..., None] * N[..., None, :]
    s = s0 / xp.where(xp.abs(gamma) > 1e-12, gamma, xp.ones_like(gamma))
    w = rel - s[..., None] * n  # foot point minus c1, in the triangle's plane
    w1, w2 = xp.sum(w * e1[..., None, :], -1), xp.sum(w * e2[..., None, :], -1)
    l2 = (g22[..., None] * w1 - g12[..., None] * w2) / det_s[..., None]
    l3 = (g11[..., None] * w2 - g12[..., None] * w1) / det_s[..., None]
    l1 = 1.0 - l2 - l3
    lam = xp.stack([l1, l2, l3], -1)
    valid = ok[..., None] & xp.all(lam >= -1e-9, -1)
    return xp.clamp_min(lam, 0.0), valid


def signed_distance(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Signed distance to the sphere-triangle volume: ``(..., P, 3), (..., 12) -> (..., P)`` (or numpy)."""
    xp = namespace(params)
    r, c = split(params)
    candidates = [
        _edge_value(points, c[..., i, :], c[..., j, :], r[..., i], r[..., j]) for i, j in _EDGES
    ]
    with xp.no_grad():
        lam, valid = _face_lambda(points, r, c)
    centre = xp.einsum("...pk,...kj->...pj", lam, c)
    radius = xp.sum(lam * r[..., None, :], -1)
    face = safe_norm(points - centre) - radius
    candidates.append(xp.where(valid, face, xp.full_like(face, float("inf"))))
    return xp.amin(xp.stack(candidates, -1), -1)


def inside(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Boolean occupancy of the sphere-triangle volume (tensors or numpy arrays)."""
    return signed_distance(points, params) <= 0.0



def inside_fast(points: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """:func:`inside` for evaluation, equal to it and faster on the CPU, without gradients.

    :func:`signed_distance` stacks four candidates (three round-cone edges and the tangent-plane
    face) and reduces them with ``min(dim=-1)``; that length-4 reduction dominates its cost. A
    point is inside exactly when some candidate is ``<= 0``, so here the same candidate values
    are or-ed together instead.
    """
    with torch.no_grad():
        r, c = split(params)
        occ = torch.zeros(points.shape[:-1], dtype=torch.bool)
        for i, j in _EDGES:
            occ |= _edge_value(points, c[..., i, :], c[..., j, :], r[..., i], r[..., j]) <= 0.0
        lam, valid = _face_lambda(points, r, c)
        centre = torch.einsum("...pk,...kj->...pj", lam, c)
        radius = (lam * r[..., None, :]).sum(-1)
        face = safe_norm(points - centre) - radius
        return occ | (valid & (face <= 0.0))


def from_raw(raw: torch.Tensor, max_radius: float = 0.5) -> torch.Tensor:
    """Map tanh-range outputs to valid parameters: radii in ``[0, max_radius]``, centres in the cube."""
    r = max_radius * 0.5 * (raw[..., 0:3] + 1.0)
    return namespace(raw).cat([r, raw[..., 3:12]], dim=-1)


def to_raw(params: torch.Tensor, max_radius: float = 0.5) -> torch.Tensor:
    """Inverse of :func:`from_raw` (radii clamped to its range)."""
    r = (2.0 * params[..., 0:3] / max_radius - 1.0).clamp(-1, 1)
    return torch.cat([r, params[..., 3:12]], dim=-1)
