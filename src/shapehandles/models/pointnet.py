"""PointNet encoders: a shared per-point MLP and a (masked) max-pool.

The same network encodes a point cloud (points in 3-D, paper Sec. 4.1: 1024 points -> 1024-d)
and a handle set (each handle a point in D dimensions, Sec. 4.2 -> 512-d). Sets of different
sizes share a batch through a mask: the MLP runs only on the real elements, so padding never
enters the batch-norm statistics or the max.
"""

from __future__ import annotations

import torch
from torch import nn

from shapehandles.models.fused_pool import linear_bn_relu_max


def mlp(widths: list[int], final_activation: bool = True) -> nn.Sequential:
    """``Linear -> BatchNorm1d -> ReLU`` for each consecutive pair of ``widths``."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if final_activation or i < len(widths) - 2:
            layers += [nn.BatchNorm1d(b), nn.ReLU()]
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """``(B, P, in_dim)`` elements (+ optional mask ``(B, P)`` bool) -> ``(B, out_dim)`` code.

    Per-element MLP ``in_dim -> 64 -> 128 -> out_dim`` (batch norm + ReLU after each layer,
    as in PointNet's vanilla encoder) followed by a max over the elements.
    """

    def __init__(self, in_dim: int = 3, out_dim: int = 1024, widths: tuple[int, ...] = (64, 128), fused: bool = True):
        super().__init__()
        self.in_dim, self.out_dim = in_dim, out_dim
        self.features = mlp([in_dim, *widths, out_dim])
        self.fused = fused  # the fused last block for unmasked input (same values, far less memory traffic)

    def per_element(self, x: torch.Tensor, layers: slice = slice(None)) -> torch.Tensor:
        """The MLP's ``layers`` on ``(V, in_dim)`` elements. The first layer runs in fp32 even under
        autocast: rounding raw coordinates to bf16 (0.4 %) alone made a toy overfit 4x worse."""
        first, *rest = list(self.features)[layers]
        with torch.autocast(device_type=x.device.type, enabled=False):
            h = first(x)
        return nn.Sequential(*rest)(h)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        b, p, _ = x.shape
        if mask is None and self.fused:
            *_, linear, bn, _relu = self.features
            f = self.per_element(x.reshape(b * p, -1), slice(0, -3)).reshape(b, p, -1)
            return linear_bn_relu_max(f, linear, bn)
        if mask is None:
            f = self.per_element(x.reshape(b * p, -1)).reshape(b, p, -1)
            return f.max(dim=1).values
        mask = mask.to(torch.bool)
        if not bool(mask.any(dim=1).all()):
            raise ValueError("every set in the batch needs at least one element")
        f = self.per_element(x[mask])  # (V, out_dim): only the real elements
        full = f.new_full((b, p, self.out_dim), float("-inf"))
        full = full.masked_scatter(mask[..., None].expand_as(full), f)
        return full.max(dim=1).values
