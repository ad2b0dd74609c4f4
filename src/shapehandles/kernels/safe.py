"""Numerically safe primitives whose gradients stay finite at degenerate inputs."""

from __future__ import annotations

from typing import TYPE_CHECKING

from shapehandles.kernels.xp import namespace, torch

if TYPE_CHECKING:
    import torch  # noqa: F811 - for annotations; at run time the lazy module


def safe_norm(x: torch.Tensor, dim: int = -1, eps: float = 1e-12, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm with a finite (zero) gradient at ``x = 0`` (also on numpy arrays).

    ``sqrt`` is only evaluated where the squared norm exceeds ``eps``; elsewhere the result is
    the exact value 0 up to ``sqrt(eps)`` and the gradient is 0 instead of NaN.
    """
    xp = namespace(x)
    sq = xp.sum(x * x, dim, keepdim)
    big = sq > eps
    return xp.where(big, xp.sqrt(xp.where(big, sq, xp.ones_like(sq))), xp.zeros_like(sq))


def safe_sqrt(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """``sqrt(max(x, 0))`` with a zero gradient where ``x <= eps``."""
    big = x > eps
    return torch.where(big, torch.sqrt(torch.where(big, x, torch.ones_like(x))), torch.zeros_like(x))


def safe_div(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """``a / b`` where ``|b| > eps``, else 0 (with finite gradients)."""
    ok = b.abs() > eps
    return torch.where(ok, a / torch.where(ok, b, torch.ones_like(b)), torch.zeros_like(a * b))
