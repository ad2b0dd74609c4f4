"""Joint refinement of all primitives (Adam on :func:`.objective.objective`), then pruning.

Each step draws a seeded mini-batch of the labelled points and of the surface samples; ``tau``
anneals geometrically from ``tau_start`` to ``tau_end``. Pruning then tries the primitives from
the smallest to the largest (by the labelled points they hold) and drops each whose removal
keeps the hard-occupancy IoU on all labelled points within ``tolerance`` of the unpruned set's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import torch

from shapehandles.errors import ShapeHandlesError
from shapehandles.fitting.objective import objective
from shapehandles.fitting.targets import Targets
from shapehandles.handles import HandleType, get_handle_type

Progress = Callable[[Iterable[int]], Iterable[int]]
StepLoss = Callable[[torch.Tensor, int], torch.Tensor]  # (params (K, D), step) -> scalar


@dataclass(frozen=True)
class RefineConfig:
    """The refinement's schedule and weights."""

    steps: int = 200
    batch: int = 2000  # labelled points per step (surface samples: a third of it)
    lr: float = 0.01
    tau_start: float = 0.03
    tau_end: float = 0.005
    surface_weight: float = 10.0
    seed: int = 0


def refine(params: np.ndarray, kind: str, targets: Targets, config: RefineConfig, progress: Progress = iter) -> np.ndarray:
    """Parameters ``(K, D)`` after ``config.steps`` joint Adam steps (float32, canonical frame)."""
    gen = torch.Generator().manual_seed(config.seed)
    points = torch.as_tensor(targets.points, dtype=torch.float32)
    inside = torch.as_tensor(targets.inside, dtype=torch.float32)
    surface = torch.as_tensor(targets.surface, dtype=torch.float32)
    ht = get_handle_type(kind)
    n_surf = max(1, config.batch // 3)

    def loss(p: torch.Tensor, i: int) -> torch.Tensor:
        tau = config.tau_start * (config.tau_end / config.tau_start) ** (i / max(1, config.steps - 1))
        sel = torch.randint(len(points), (config.batch,), generator=gen)
        ssel = torch.randint(len(surface), (n_surf,), generator=gen)
        return objective(ht, p, points[sel], inside[sel], surface[ssel], tau, config.surface_weight)

    return adam_steps(params, ht, loss, config.steps, config.lr, progress)


def adam_steps(params: np.ndarray, ht: HandleType, loss: StepLoss, steps: int, lr: float, progress: Progress = iter) -> np.ndarray:
    """``params (K, D)`` after ``steps`` Adam steps on ``loss``, in the type's free variables
    (``HandleType.to_free``), so that every step's parameters are valid; float32, returned as float64."""
    if ht.to_free is None or ht.from_free is None:
        raise ShapeHandlesError(f"{ht.name} handles cannot be optimised directly (the type has no free variables)")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: a second intra-op thread only adds synchronisation
    try:
        x = ht.to_free(torch.as_tensor(params, dtype=torch.float32)).requires_grad_(True)
        m, v = torch.zeros_like(x), torch.zeros_like(x)
        for i in progress(range(steps)):
            x.grad = None
            loss(ht.from_free(x), i).backward()
            with torch.no_grad():
                _adam_update(x, x.grad, m, v, i + 1, lr)
        with torch.no_grad():
            return ht.from_free(x).double().numpy()
    finally:
        torch.set_num_threads(threads)


def _adam_update(x: torch.Tensor, g: torch.Tensor, m: torch.Tensor, v: torch.Tensor, t: int, lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
    """One step of ``torch.optim.Adam``'s single-tensor update, in place. Written out because the
    first ``torch.optim`` optimiser imports ``torch._dynamo`` (about 1 s of CPU), which a one-shot
    command such as ``parse --refine`` or ``fit`` would pay on every run."""
    m.lerp_(g, 1 - betas[0])
    v.mul_(betas[1]).addcmul_(g, g, value=1 - betas[1])
    denom = (v.sqrt() / (1 - betas[1] ** t) ** 0.5).add_(eps)
    x.addcdiv_(m, denom, value=-lr / (1 - betas[0] ** t))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def occupancy_iou(params: np.ndarray, kind: str, targets: Targets) -> float:
    """Hard IoU of the union of ``params`` against the mesh at the labelled points."""
    occ = _memberships(params, kind, targets).any(axis=0)
    return _iou(occ, targets.inside)


def _memberships(params: np.ndarray, kind: str, targets: Targets) -> np.ndarray:
    with torch.no_grad():
        p = torch.as_tensor(targets.points, dtype=torch.float64)
        return get_handle_type(kind).inside(p[None], torch.as_tensor(params, dtype=torch.float64)).numpy()


def prune(params: np.ndarray, kind: str, targets: Targets, tolerance: float = 0.005) -> np.ndarray:
    """The rows of ``params`` that remain after dropping those that add (almost) nothing."""
    member = _memberships(params, kind, targets)
    floor = _iou(member.any(axis=0), targets.inside) - tolerance
    keep = np.ones(len(params), dtype=bool)
    for k in np.argsort(member.sum(axis=1), kind="stable"):
        keep[k] = False
        if not keep.any() or _iou(member[keep].any(axis=0), targets.inside) < floor:
            keep[k] = True
    return params[keep]
