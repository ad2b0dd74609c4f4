"""The up-axis network: small MLPs scoring each candidate axis's profile (:mod:`.features`).

The six rows of a shape's profiles get one score each, and a softmax over them says which input
axis points up (:data:`shapehandles.up_axis.UP_AXES` order). The same weights score every row, so
the answer turns with the shape. The shipped estimator is an ensemble of such MLPs, trained from
different seeds, whose probabilities are averaged: one MLP's answer on a hard mesh (a dog
mid-leap) flips from seed to seed, the average much less.
"""

from __future__ import annotations

import torch
from torch import nn

from shapehandles.orient.features import SIZE


class UpNet(nn.Module):
    """``(B, K, size)`` profiles -> ``(B, K)`` logits of each candidate (an up axis of six; a
    front of four, :mod:`shapehandles.orient.front`)."""

    def __init__(self, widths: tuple[int, ...] = (128, 64), size: int = SIZE) -> None:
        super().__init__()
        layers, c = [], size
        for w in widths:
            layers += [nn.Linear(c, w), nn.ReLU()]
            c = w
        self.score = nn.Sequential(*layers, nn.Linear(c, 1))

    def forward(self, profiles: torch.Tensor) -> torch.Tensor:
        return self.score(profiles).squeeze(-1)


class UpEnsemble(nn.Module):
    """``(B, 6, SIZE)`` -> ``(B, 6)`` log of the members' mean probabilities (a softmax of it gives them back)."""

    def __init__(self, members: int, widths: tuple[int, ...] = (128, 64), size: int = SIZE) -> None:
        super().__init__()
        self.members = nn.ModuleList(UpNet(widths, size) for _ in range(members))

    def forward(self, profiles: torch.Tensor) -> torch.Tensor:
        probs = torch.stack([torch.softmax(m(profiles), dim=-1) for m in self.members]).mean(0)
        return torch.log(probs.clamp_min(1e-12))
