"""Test-time refinement of a parse (``parse --refine``): its handles fitted to the input shape itself.

The parser's handles are a prediction; this moves the existing ones onto the points they came
from (beyond the paper). The objective, on the shape's canonical points ``X`` and the existing
handles ``H`` (the existence terms: only handles with existence > 0.5 count, as in the set losses):

* coverage: the mean ``|d_H(x)|`` over ``x`` in ``X``, the distance from each point to the union's
  surface (the handle type's signed distance, as ``fit`` uses it);
* precision: the mean over each handle's surface samples (``HandleType.sample_surface``, seeded)
  of the distance to the nearest point of ``X``, averaged over the handles.

The candidates are the existing handles and, with ``revive`` (``parse --refine --revive``), the
ones the parser switched off, whose parameters it predicts all the same. Candidates whose removal
lowers the objective are pruned first (smallest first), so that fewer are optimised. A switched-off
handle therefore comes back only where keeping it lowers the objective: where it covers points the
existing ones miss, or, since precision is a mean over the handles, where it fits the surface
better than the average handle does. Adam (``fitting.refine.adam_steps``, in the type's free
variables) then minimises coverage plus a surrogate of precision: every few steps each handle's samples are matched to
their nearest input points, and ``|d_h(x)|`` at those points pulls the handle's surface onto them.
A second pruning follows. Pruned handles get existence 0, revived ones 1, both listed in the
summary; the result is kept only if its objective is below the parse's (its existing handles'):
refinement never makes it worse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from shapehandles.fitting.refine import adam_steps
from shapehandles.handle_file import EXISTS, HandleSet
from shapehandles.handles import HandleType, get_handle_type
from shapehandles.threads import torch_threads


@dataclass(frozen=True)
class RefineSettings:
    """The schedule and sample sizes of one refinement."""

    steps: int = 100
    lr: float = 0.005
    points: int = 2048  # input points the objective sees (a seeded subset)
    samples: int = 64  # surface samples per handle for precision
    rematch_every: int = 20  # steps between re-matching the handles' samples to input points
    seed: int = 0
    revive: bool = False  # the parser's switched-off handles are candidates too (docs/models.md)


class Objective:
    """Coverage + precision of handles ``(K, D)`` on fixed canonical points, evaluated exactly."""

    def __init__(self, ht: HandleType, points: np.ndarray, samples: int, seed: int):
        self.ht, self.points, self.samples, self.seed = ht, points, samples, seed
        self.tree = cKDTree(points)
        self.points_t = torch.as_tensor(points, dtype=torch.float32)

    def surface(self, params: np.ndarray) -> np.ndarray:
        """``(K, S, 3)`` seeded surface samples of each handle."""
        return np.stack([self.ht.sample_surface(p, self.samples, seed=self.seed + k) for k, p in enumerate(params)])

    def parts(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each handle's signed distance at the points ``(K, P)`` and its precision gap ``(K,)``."""
        with torch.no_grad():
            d = self.ht.signed_distance(self.points_t[None], torch.as_tensor(params, dtype=torch.float32)).numpy()
        gaps, _ = self.tree.query(self.surface(params).reshape(-1, 3))
        return d, gaps.reshape(len(params), -1).mean(axis=1)

    @staticmethod
    def value(d: np.ndarray, gaps: np.ndarray) -> float:
        """The objective of the handles whose rows these are (none: infinite)."""
        return float(np.abs(d.min(axis=0)).mean() + gaps.mean()) if len(d) else float("inf")

    def __call__(self, params: np.ndarray) -> float:
        return self.value(*self.parts(params)) if len(params) else float("inf")


def refine_handles(hs: HandleSet, points: np.ndarray, settings: RefineSettings = RefineSettings()) -> tuple[HandleSet, dict]:
    """``hs`` (canonical frame) refined against canonical ``points (P, 3)``, and a summary:
    ``objective_before``, ``objective_after`` (None when no handle exists), ``steps``, ``pruned``
    (indices into ``hs`` whose existence became 0) and ``revived`` (those whose existence became 1)."""
    with torch_threads(1):  # small tensors; a second thread only adds synchronisation (40x slower on a busy CPU)
        return _refine(hs, points, settings)


def objective_on(ht: HandleType, points: np.ndarray, settings: RefineSettings) -> Objective:
    """The objective a refinement with ``settings`` minimises, on its seeded subset of ``points``."""
    rng = np.random.default_rng(settings.seed)
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[rng.choice(len(pts), settings.points, replace=False)] if len(pts) > settings.points else pts
    return Objective(ht, pts, settings.samples, settings.seed)


def _refine(hs: HandleSet, points: np.ndarray, settings: RefineSettings) -> tuple[HandleSet, dict]:
    ht = get_handle_type(hs.type)
    objective = objective_on(ht, points, settings)
    alive = np.flatnonzero(hs.existence > EXISTS)
    out = HandleSet(hs.type, hs.params.copy(), hs.existence.copy(), frame=hs.frame, meta=dict(hs.meta))
    if not len(alive):
        return out, {"objective_before": None, "objective_after": None, "steps": 0, "pruned": [], "revived": []}
    before = objective(hs.params[alive])
    candidates = np.arange(len(hs.params)) if settings.revive else alive
    rows = candidates[_prune(objective, hs.params[candidates])]  # what only adds error goes first: fewer to optimise
    params = _optimise(objective, hs.params[rows], settings) if settings.steps else hs.params[rows]
    keep = _prune(objective, params)
    after = objective(params[keep])  # afresh: each handle's samples are seeded by its place in the set
    pruned: list[int] = []
    revived: list[int] = []
    if after < before:
        out.params[rows] = params
        kept = set(rows[keep].tolist())
        pruned = sorted(set(alive.tolist()) - kept)
        revived = sorted(kept - set(alive.tolist()))
        out.existence[pruned] = 0.0
        out.existence[revived] = 1.0
    else:
        after = before
    summary = {"objective_before": before, "objective_after": after, "steps": settings.steps, "pruned": pruned,
               "revived": revived}
    return out, summary


def _optimise(objective: Objective, start: np.ndarray, settings: RefineSettings) -> np.ndarray:
    """Adam on coverage + the matched precision surrogate, re-matched every ``rematch_every`` steps."""
    n = len(objective.points)
    shared = objective.points_t[None].expand(len(start), -1, -1)
    probes: list[torch.Tensor] = []  # (K, P + S, 3): the input points, then each handle's matches

    def loss(p: torch.Tensor, i: int) -> torch.Tensor:
        if i % settings.rematch_every == 0:
            samples = objective.surface(p.detach().double().numpy())
            _, idx = objective.tree.query(samples.reshape(-1, 3))
            matched = torch.as_tensor(objective.points[idx].reshape(samples.shape), dtype=torch.float32)
            probes[:] = [torch.cat([shared, matched], dim=1)]
        d = objective.ht.signed_distance(probes[0], p)  # one kernel call for both terms
        return d[:, :n].min(dim=0).values.abs().mean() + d[:, n:].abs().mean()

    return adam_steps(start, objective.ht, loss, settings.steps, settings.lr)


def _prune(objective: Objective, params: np.ndarray) -> np.ndarray:
    """Keep-mask over ``params``: drop, smallest first, each handle whose removal lowers the objective."""
    d, gaps = objective.parts(params)
    keep = np.ones(len(params), dtype=bool)
    best = objective.value(d, gaps)
    size = [np.prod(np.ptp(b, axis=0)) for b in objective.ht.boxes(params)]
    for k in np.argsort(size, kind="stable"):
        keep[k] = False
        value = objective.value(d[keep], gaps[keep])
        if value < best:
            best = value
        else:
            keep[k] = True
    return keep
