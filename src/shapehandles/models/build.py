"""The network a :class:`ModelConfig` describes, initialised from a seed."""

from __future__ import annotations

import torch

from shapehandles.models.config import ModelConfig
from shapehandles.models.handle_model import HandleModel


def build_model(config: ModelConfig, seed: int = 0) -> HandleModel:
    """The network of ``config`` with weights drawn from ``seed`` (the global RNG is left as it was)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return HandleModel(
            config.kind, config.handle_type, config.num_handles, config.latent_dim, config.hidden,
            config.prior_components, config.prior_rank,
        )
