"""The three networks of the paper behind one module: parser, auto-encoder and VAE.

* ``parser``: PointNet over ``num_points`` points -> 1024-d code -> set decoder (Sec. 4.1).
* ``autoencoder``: PointNet over the handles (each a point in D dimensions, masked for set
  size) -> 512-d code -> set decoder (Sec. 4.2).
* ``vae``: the auto-encoder with a 256-d code ``Q(x)``; in training the decoder sees the noisy
  code ``Q(x) + delta``, ``delta ~ N(0, cI)`` and the loss adds ``lambda L_reg`` (Sec. 4.3,
  :func:`shapehandles.losses.vae_regulariser`). At test time ``z ~ prior`` is decoded: the
  paper's ``N(0, I)``, or (ours, the default) ``prior``, a :class:`~shapehandles.models.prior.CodePrior`
  fitted to the training codes when training ends.
"""

from __future__ import annotations

import torch
from torch import nn

from shapehandles.handles import get_handle_type
from shapehandles.model_kinds import KINDS, Kind
from shapehandles.models.decoder import SetDecoder
from shapehandles.models.pointnet import PointNetEncoder
from shapehandles.models.prior import CodePrior


class HandleModel(nn.Module):
    """Encoder + two-branch set decoder. ``encode`` takes points or handle sets by ``kind``."""

    def __init__(
        self, kind: Kind, handle_type: str, num_handles: int, latent_dim: int, hidden: int = 256,
        prior_components: int = 0, prior_rank: int = 0,
    ):
        super().__init__()
        if kind not in KINDS:
            raise ValueError(f"unknown model kind {kind!r}; use one of {', '.join(KINDS)}")
        self.kind = kind
        self.latent_dim = latent_dim
        in_dim = 3 if kind == "parser" else get_handle_type(handle_type).num_params
        self.encoder = PointNetEncoder(in_dim, latent_dim)
        # The pooled PointNet feature ends in ReLU, so it is never negative; a VAE's code must be
        # able to match N(0, I), hence a linear map after the pool (VAE only).
        self.to_latent = nn.Linear(latent_dim, latent_dim) if kind == "vae" else nn.Identity()
        self.decoder = SetDecoder(latent_dim, handle_type, num_handles, hidden)
        self.prior = CodePrior(latent_dim, prior_components, prior_rank) if kind == "vae" and prior_components > 0 else None

    def encode(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Points ``(B, P, 3)`` (parser) or handle params ``(B, M, D)`` + mask -> code ``(B, Z)``."""
        return self.to_latent(self.encoder(x, None if self.kind == "parser" else mask))

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.decoder(z)

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor | None = None, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(code, params, existence)``; ``noise`` (the VAE's ``delta``) is added to the code first."""
        z = self.encode(x, mask)
        params, existence = self.decode(z if noise is None else z + noise)
        return z, params, existence

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """What alternating training trains in each stage: encoder + ``g_p``, then ``g_e``."""
        return {
            "params": [*self.encoder.parameters(), *self.to_latent.parameters(), *self.decoder.params_branch.parameters()],
            "existence": list(self.decoder.existence_branch.parameters()),
        }


def model_size_bytes(model: nn.Module) -> int:
    """Bytes of all parameters and buffers as stored (float32: 4 bytes each)."""
    tensors = [*model.parameters(), *model.buffers()]
    return sum(t.numel() * t.element_size() for t in tensors)
