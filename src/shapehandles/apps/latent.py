"""What every application shares: the model check, handle sets <-> tensors, the coverage
objective in latent space and the Adam loop on ``z`` (paper Sec. 4.4).

The applications take a loaded generative model (``shapehandles.inference.load_checkpoint``:
``encode(handle_sets) -> z``, ``decode(z) -> (params, existence)`` differentiable in ``z``) and
optimise only ``z``: the network's weights are never touched, and their gradients are never
computed (:func:`torch.autograd.grad` w.r.t. ``z`` alone).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from shapehandles import losses
from shapehandles.app_configs import OptimiserConfig  # noqa: F401 - re-exported; defined torch-free
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS, HandleSet
from shapehandles.handles import get_handle_type
from shapehandles.kernels.similarity import pairwise_sq_dist, probe_grid
from shapehandles.threads import torch_threads

GENERATIVE_KINDS = ("vae", "autoencoder")


def require_generative(model: Any, what: str) -> None:
    """Refuse a parser checkpoint (it maps points to handles and has no latent space of handle sets)."""
    kind = getattr(model, "kind", None)
    if kind not in GENERATIVE_KINDS:
        src = getattr(model, "path", None) or "the checkpoint"
        raise ShapeHandlesError(
            f"{src} is a {kind!r} model; {what} needs a VAE or auto-encoder checkpoint (kind 'vae' or 'autoencoder')"
        )


def type_name(model: Any) -> str:
    """The model's handle type name (``handle_type`` may be a :class:`HandleType` or its name)."""
    ht = model.handle_type
    return ht if isinstance(ht, str) else ht.name


def model_device(model: Any) -> torch.device:
    dev = getattr(model, "device", None)
    return torch.device(dev) if dev is not None else torch.device("cpu")


def model_probes(model: Any) -> torch.Tensor:
    """The probe grid the model was trained with (its config's ``probes_per_axis``, paper: 4)."""
    cfg = getattr(model, "config", None)
    n = int(getattr(cfg, "probes_per_axis", 4) or 4)
    return probe_grid(n, device=model_device(model))


def check_handles(model: Any, handles: HandleSet, where: str) -> None:
    """The set must be of the model's handle type and hold at least one existing handle."""
    if handles.type != type_name(model):
        raise ShapeHandlesError(f"{where} holds {handles.type} handles but the model generates {type_name(model)} handles")
    if int((handles.existence > EXISTS).sum()) == 0:
        raise ShapeHandlesError(f"{where} has no existing handles (existence > 0.5)")


def target_tensor(handles: HandleSet, device: torch.device) -> torch.Tensor:
    """The existing handles as ``(1, M, D)`` float32."""
    return torch.as_tensor(handles.existing().params, dtype=torch.float32, device=device)[None]


def encode(model: Any, handles: Sequence[HandleSet]) -> torch.Tensor:
    """``(B, Z)`` codes of the sets' existing handles, detached, on the model's device."""
    z = model.encode([h.existing() for h in handles])
    return torch.as_tensor(z, dtype=torch.float32).detach().to(model_device(model))


def prior(model: Any, n: int, seed: int, std: float = 1.0, kind: str = "auto") -> torch.Tensor:
    """``n`` codes from the model's prior at temperature ``std`` (seeded: same seed, same codes):
    a VAE's fitted prior where it has one (``kind`` auto), else ``N(0, std^2 I)``."""
    return model.sample_codes(n, seed, std, kind)


def per_set_coverage(dist: torch.Tensor, existence: torch.Tensor) -> torch.Tensor:
    """``C(z, A)`` (eq. 4) for each set of the batch, ``(B,)``: sum over targets, not averaged."""
    sd, w = losses.coverage_weights(dist, existence)
    return (sd * w).sum(dim=2).sum(dim=1)


@dataclass
class Fit:
    """The decoded sets at the optimised codes and how well they cover the target."""

    z: torch.Tensor  # (B, Z)
    params: torch.Tensor  # (B, N, D)
    existence: torch.Tensor  # (B, N)
    coverage: torch.Tensor  # (B,) C(z, A)
    dist: torch.Tensor  # (B, N, M) D between generated and target handles
    seconds: float


class Coverage:
    """``z -> C(z, A)`` for a fixed target ``A (1, M, D)``: the target's distance-field embedding
    (eq. 2) is computed once, the generated handles' at every call."""

    def __init__(self, model: Any, target: torch.Tensor):
        self.model = model
        self.handle_type = get_handle_type(type_name(model))
        self.probes = model_probes(model)
        self.target_embedding = losses.embed(target, self.probes, self.handle_type)  # (1, M, P)

    def __call__(self, z: torch.Tensor):
        """Decode ``z (B, Z)``: ``(params, existence, dist (B, N, M), C (B,))``."""
        params, existence = self.model.decode(z)
        emb = losses.embed(params, self.probes, self.handle_type)
        dist = pairwise_sq_dist(emb, self.target_embedding.expand(len(z), -1, -1))
        return params, existence, dist, per_set_coverage(dist, existence)


def optimise(
    model: Any,
    z0: torch.Tensor,
    target: torch.Tensor,
    penalty: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    config: OptimiserConfig,
) -> Fit:
    """``z* = argmin_z C(z, A) + penalty(z, existence)`` from each row of ``z0`` (independently:
    the batch is summed, and the decoder's batch norm is in eval mode, so rows do not interact)."""
    config.validate()
    coverage = Coverage(model, target)
    t0 = time.perf_counter()
    z = z0.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([z], lr=config.lr)
    with torch_threads(config.threads):
        for _ in range(config.steps):
            _, existence, _, cov = coverage(z)
            loss = (cov + penalty(z, existence)).sum()
            if not torch.isfinite(loss):
                raise ShapeHandlesError(f"latent optimisation diverged (objective {loss.item()}); try a smaller --lr")
            (grad,) = torch.autograd.grad(loss, z)
            z.grad = grad
            opt.step()
        with torch.no_grad():
            params, existence, dist, cov = coverage(z)
    return Fit(z.detach(), params, existence, cov, dist, time.perf_counter() - t0)


def matches(dist: torch.Tensor, existence: torch.Tensor) -> list[list[int]]:
    """Per set, for each target handle the index of the nearest existing generated handle (by ``D``)."""
    d = dist.masked_fill(~(existence > EXISTS)[..., None], float("inf"))
    idx = d.argmin(dim=1)  # (B, M)
    ok = torch.isfinite(d.min(dim=1).values)
    return [[int(i) for i, k in zip(row, good) if k] for row, good in zip(idx.tolist(), ok.tolist())]


def match_distance(dist: torch.Tensor, existence: torch.Tensor) -> list[float | None]:
    """Per set, the mean over target handles of ``D`` to the nearest existing generated handle
    (0 = every given handle is reproduced exactly; None when no generated handle exists)."""
    d = dist.masked_fill(~(existence > EXISTS)[..., None], float("inf"))
    return [v if np.isfinite(v) else None for v in d.min(dim=1).values.mean(dim=1).tolist()]


def to_handlesets(model: Any, params: torch.Tensor, existence: torch.Tensor, like: HandleSet | None, metas) -> list[HandleSet]:
    """Decoded tensors as :class:`HandleSet` (all ``N`` handles with their existence), in ``like``'s frame."""
    p = params.detach().cpu().double().numpy()
    e = existence.detach().cpu().double().clamp(0, 1).numpy()
    frame = like.frame if like is not None else None
    return [HandleSet(type_name(model), p[i], e[i], frame, metas[i]) for i in range(len(p))]


def summary(hs: HandleSet) -> dict[str, float | int]:
    """``existing`` (count above 0.5) and ``existence_sum`` of a decoded set."""
    return {"existing": int((hs.existence > EXISTS).sum()), "existence_sum": round(float(hs.existence.sum()), 6)}
