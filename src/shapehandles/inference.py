"""Use a trained checkpoint: parse point clouds, encode / decode handle sets, sample the VAE.

``load_checkpoint(path)`` gives a :class:`LoadedModel` in eval mode (batch norm uses its running
statistics, so results do not depend on what else is in a batch). This is what the
applications, the editor and the evaluator build on. It reads checkpoints of format 1 and 2 and
imports no training code (no loop, no DDP): only :mod:`shapehandles.models`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet
from shapehandles.devices import pick_device
from shapehandles.inference_numpy import ConfigView, handle_set, parser_input
from shapehandles.models import ModelConfig, build_model
from shapehandles.models import checkpoint as ckpt_file


@dataclass
class LoadedModel(ConfigView):
    """A trained network, its config and the preset it was trained from. ``kind`` is ``parser``,
    ``autoencoder`` or ``vae``."""

    config: ModelConfig
    model: torch.nn.Module
    path: Path
    device: torch.device
    preset: str = "custom"

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    @property
    def num_handles(self) -> int:
        return self.config.num_handles

    # --- parsing ----------------------------------------------------------------------

    def parse_points(self, points: np.ndarray, seed: int = 0, normalize: bool = True) -> HandleSet:
        """Handles for one point cloud ``(N, 3)``, resampled (seeded) to the model's point count.

        With ``normalize`` the points are first brought into the canonical frame (bounding-box
        centre at the origin, farthest point at distance 1) and the result's ``frame`` maps the
        handles back to the input's coordinates; without it the points must already be canonical.
        """
        if self.kind != "parser":
            raise ShapeHandlesError(f"{self.path}: a {self.kind} checkpoint encodes handle sets, not point clouds")
        pts, frame = parser_input(points, self.config.num_points, seed, normalize)
        x = torch.as_tensor(pts, dtype=torch.float32, device=self.device)[None]
        with torch.no_grad():
            _, params, existence = self.model(x)
        hs = self._handlesets(params, existence)[0]
        hs.frame = frame if frame is not None else Frame()
        return hs

    # --- encode / decode --------------------------------------------------------------

    def encode(self, handle_sets: list[HandleSet]) -> torch.Tensor:
        """Codes ``(B, Z)`` of handle sets (each its existing handles); for a VAE the mean code ``Q(x)``."""
        if self.kind == "parser":
            raise ShapeHandlesError(f"{self.path}: a parser checkpoint encodes point clouds; use parse_points")
        if not handle_sets:
            raise ShapeHandlesError("encode needs at least one handle set")
        sets = [hs.existing() for hs in handle_sets]
        for i, hs in enumerate(sets):
            if hs.type != self.handle_type.name:
                raise ShapeHandlesError(f"handle set {i} holds {hs.type} handles; this model uses {self.handle_type.name}")
            if len(hs) == 0:
                raise ShapeHandlesError(f"handle set {i} has no existing handles to encode")
        m = max(len(hs) for hs in sets)
        params = torch.zeros(len(sets), m, self.handle_type.num_params)
        mask = torch.zeros(len(sets), m, dtype=torch.bool)
        for i, hs in enumerate(sets):
            params[i, : len(hs)] = torch.as_tensor(hs.params, dtype=torch.float32)
            mask[i, : len(hs)] = True
        with torch.no_grad():
            return self.model.encode(params.to(self.device), mask.to(self.device))

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``z (B, Z)`` -> ``params (B, N, D)``, ``existence (B, N)``; differentiable w.r.t. ``z``."""
        z = torch.as_tensor(z, dtype=torch.float32, device=self.device)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise ShapeHandlesError(f"expected codes of shape (B, {self.latent_dim}), got {tuple(z.shape)}")
        return self.model.decode(z)

    def decode_handlesets(self, z: torch.Tensor) -> list[HandleSet]:
        """One :class:`HandleSet` per code, all ``N`` handles with their existence kept."""
        with torch.no_grad():
            return self._handlesets(*self.decode(z))

    # --- the VAE's prior ----------------------------------------------------------------

    @property
    def prior_name(self) -> str:
        """``fitted`` (a prior fitted to the training codes, :mod:`shapehandles.models.prior`) or
        ``standard`` (the paper's ``N(0, I)``: auto-encoders, and VAEs trained without one)."""
        prior = getattr(self.model, "prior", None)
        return "fitted" if prior is not None and prior.is_fitted else "standard"

    def resolve_prior(self, prior: str = "auto") -> str:
        """The prior a request names: ``fitted`` or ``standard`` (``auto``: fitted where there is one)."""
        if prior not in ("auto", "fitted", "standard"):
            raise ShapeHandlesError(f"unknown prior {prior!r}; use auto, fitted or standard")
        if prior == "fitted" and self.prior_name != "fitted":
            raise ShapeHandlesError(f"{self.path}: this checkpoint has no fitted prior; use --prior standard")
        return self.prior_name if prior == "auto" else prior

    def sample_codes(self, n: int, seed: int = 0, temperature: float = 1.0, prior: str = "auto") -> torch.Tensor:
        """``(n, Z)`` codes from :meth:`resolve_prior`'s prior, on the model's device; the same seed
        gives the same codes."""
        g = torch.Generator().manual_seed(int(seed))
        if self.resolve_prior(prior) == "standard":
            z = temperature * torch.randn(n, self.latent_dim, generator=g)
        else:
            z = self.model.prior.sample(n, g, temperature)
        return z.to(self.device)

    def prior_covariance(self, prior: str = "auto") -> np.ndarray:
        """``(Z, Z)`` covariance of the codes :meth:`sample_codes` draws (at temperature 1)."""
        if self.resolve_prior(prior) == "standard":
            return np.eye(self.latent_dim)
        return self.model.prior.covariance().cpu().numpy()

    def sample(self, n: int, seed: int = 0) -> list[HandleSet]:
        """``n`` handle sets decoded from ``z ~ prior`` (seeded); needs a VAE."""
        if self.kind != "vae":
            raise ShapeHandlesError(f"{self.path}: sampling needs a vae checkpoint, this one is a {self.kind}")
        return self.decode_handlesets(self.sample_codes(n, seed))

    def _handlesets(self, params: torch.Tensor, existence: torch.Tensor) -> list[HandleSet]:
        p, e = params.detach().cpu().double().numpy(), existence.detach().cpu().double().numpy()
        return [handle_set(self.handle_type, p[i], e[i], self.path, self.preset) for i in range(len(p))]


def load_checkpoint(path: str | os.PathLike, device: str = "auto") -> LoadedModel:
    """Load a checkpoint file (or a run folder's) for inference, in eval mode."""
    ck = ckpt_file.read(path)
    config = ck.model_config()
    model = build_model(config)  # every weight is then overwritten: the seed does not matter
    ckpt_file.load_weights(model, ck.weights, ck.path)
    dev = pick_device(device)
    model.to(dev).eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return LoadedModel(config, model, ck.path, dev, ck.preset)
