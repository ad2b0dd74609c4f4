"""The two-branch set decoder ``g = (g_p, g_e)`` (paper Sec. 3.2 and 4.1).

Both branches are 3 fully connected layers of 256 units with batch norm and ReLU, then a last
linear layer: ``g_p`` gives ``N x D`` values through tanh and the handle type's ``from_raw``
(valid parameters), ``g_e`` gives ``N`` existence probabilities through a sigmoid.

Existence starts at 1 (the paper's initialisation for alternating training): the last layer of
``g_e`` has zero weights and bias :data:`EXISTENCE_INIT_LOGIT`, so every output is
``sigmoid(9) = 0.999877`` for every input. We stop short of exactly 1.0 on purpose: in float32
``sigmoid(x) == 1.0`` for ``x > ~16.6`` and then its gradient ``e (1 - e)`` is exactly 0, so
stage 2 could never move it. With zero weights the gradient still reaches them
(``h * dL/dlogit``), so existence can become input-dependent in stage 2.
"""

from __future__ import annotations

import torch
from torch import nn

from shapehandles.handles import get_handle_type
from shapehandles.models.pointnet import mlp

EXISTENCE_INIT_LOGIT = 9.0


class SetDecoder(nn.Module):
    """``(B, in_dim)`` code -> ``params (B, N, D)`` (valid for the handle type), ``existence (B, N)``."""

    def __init__(self, in_dim: int, handle_type: str, num_handles: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        self.handle_type = get_handle_type(handle_type)
        self.num_handles = num_handles
        d = self.handle_type.num_params
        widths = [in_dim] + [hidden] * layers
        self.params_branch = nn.Sequential(mlp(widths), nn.Linear(hidden, num_handles * d))  # g_p
        self.existence_branch = nn.Sequential(mlp(widths), nn.Linear(hidden, num_handles))  # g_e
        last = self.existence_branch[-1]
        nn.init.zeros_(last.weight)
        nn.init.constant_(last.bias, EXISTENCE_INIT_LOGIT)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # Under mixed precision the hidden layers run in bf16; the last layers and what follows
        # run in fp32, so handle parameters and existence keep full precision for the set losses.
        hp, he = self.params_branch[:-1](z), self.existence_branch[:-1](z)
        with torch.autocast(device_type=z.device.type, enabled=False):
            raw = torch.tanh(self.params_branch[-1](hp.float())).reshape(z.shape[0], self.num_handles, -1)
            return self.handle_type.from_raw(raw), torch.sigmoid(self.existence_branch[-1](he.float()))
