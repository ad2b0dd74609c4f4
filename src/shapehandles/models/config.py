"""What describes a network, torch-free: :class:`ModelConfig` (``train --help`` reads it without torch).

Defaults are the paper's parser (Sec. 4.1): 30 cuboids, a 1024-d code, 1024 input points. The
seed that initialises the weights is the run's (``TrainConfig.seed``), passed to
:func:`shapehandles.models.build_model` beside this config.
"""

from __future__ import annotations

from dataclasses import dataclass

from shapehandles.errors import ShapeHandlesError
from shapehandles.handles import get_handle_type, handle_type_names
from shapehandles.model_kinds import KINDS, Kind


@dataclass
class ModelConfig:
    """The network: its kind, handle type, set size and widths."""

    kind: Kind = "parser"
    """parser: points -> handles; autoencoder / vae: handles -> handles."""
    handle_type: str = "cuboid"
    num_handles: int = 30
    """N, the largest set the decoder generates (paper: 30 cuboids, 50 sphere-meshes)."""
    latent_dim: int = 1024
    hidden: int = 256
    num_points: int = 1024
    """Points per input shape (parser); each shape's points are resampled to this many."""
    prior_components: int = 256
    """VAE: the most Gaussian components of the sampling prior, fitted to the training codes when
    training ends; n training shapes fill at most n // 6 (ours; 0: sample the paper's N(0, I);
    docs/training.md, "The VAE's prior")."""
    prior_rank: int = 16
    """VAE: each prior component's covariance is stored as its top r principal directions plus an
    isotropic rest (probabilistic PCA, K x Z x r floats); 0 (or >= the code size): full Cholesky
    factors, K x Z x Z floats."""

    def validate(self) -> "ModelConfig":
        """Raise one clear line for a value that cannot work."""
        if self.kind not in KINDS:
            raise ShapeHandlesError(f"unknown model kind {self.kind!r}; use one of {', '.join(KINDS)}")
        if self.handle_type not in handle_type_names():
            raise ShapeHandlesError(f"unknown handle type {self.handle_type!r}; known: {', '.join(handle_type_names())}")
        for name in ("num_handles", "latent_dim", "hidden", "num_points"):
            if getattr(self, name) < 1:
                raise ShapeHandlesError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        for name in ("prior_components", "prior_rank"):
            if getattr(self, name) < 0:
                raise ShapeHandlesError(f"--{name.replace('_', '-')} must be at least 0, got {getattr(self, name)}")
        return self

    @property
    def num_params(self) -> int:
        return get_handle_type(self.handle_type).num_params


def legacy_fields(model: dict) -> dict:
    """Fields a model config written before them lacks, with the values that give what those runs
    did: a VAE then sampled N(0, I) (no fitted prior), and one written before the low-rank prior
    stored full covariances. Merge them under the config's own fields."""
    return {"prior_components": 0, "prior_rank": 0} if model.get("kind") == "vae" else {}
