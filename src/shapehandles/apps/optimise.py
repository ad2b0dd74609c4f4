"""Completion and editing by gradient descent on the latent code (paper Sec. 4.4, eq. 6-7).

* completion: ``z* = argmin_z C(z, A) + gamma sum_i e_i(z)``, from several starts for several
  proposals; ``gamma`` trades reproducing ``A`` against the number of handles.
* editing: ``z* = argmin_z C(z, A') + gamma ||z - z_A||_2`` with ``z_A`` the code of the
  original; the rest of the shape follows the user's change but keeps its structure.

``C`` is the coverage of eq. 4 (sum over the given handles of the existence-weighted distance
to the generated ones), so it reaches 0 when every given handle is generated exactly.
"""

from __future__ import annotations

from typing import Any

import torch

from shapehandles.app_configs import DEFAULT_COMPLETE_GAMMA, DEFAULT_EDIT_GAMMA, CompleteConfig, EditConfig
from shapehandles.apps.latent import (
    check_handles,
    Coverage,
    encode,
    match_distance,
    matches,
    model_device,
    optimise,
    prior,
    require_generative,
    summary,
    target_tensor,
    to_handlesets,
)
from shapehandles.handle_file import HandleSet

_NORM_EPS = 1e-12  # ||z - z_A|| is not differentiable at 0, where editing starts


def _starts(model: Any, z_a: torch.Tensor, config: CompleteConfig) -> torch.Tensor:
    k = config.proposals
    noise = prior(model, k, config.seed, config.spread)
    if model.kind == "vae":
        rest = noise[1:]
    else:  # an auto-encoder has no prior: perturb the partial set's code at its own scale
        scale = z_a.pow(2).mean().sqrt().clamp_min(1e-6)
        rest = z_a + scale * noise[1:]
    return torch.cat([z_a, rest])[:k]


def complete(
    model: Any,
    partial: HandleSet,
    gamma: float = DEFAULT_COMPLETE_GAMMA,
    proposals: int = 1,
    config: CompleteConfig | None = None,
) -> list[HandleSet]:
    """Complete ``partial`` into full shapes: ``proposals`` sets, best objective first.

    ``config`` overrides everything (then ``gamma`` and ``proposals`` are ignored). Each set's
    ``meta`` holds the metrics: ``coverage`` (C of the given handles at the result) and
    ``coverage_start`` (at the start), ``match_distance`` (mean D from each given handle to
    its nearest existing result handle), ``matches`` (those handles' indices), ``objective``,
    ``existing``, ``existence_sum``, ``gamma``, ``start`` and ``seconds``.
    """
    require_generative(model, "completion")
    cfg = (config or CompleteConfig(gamma=gamma, proposals=proposals)).validate()
    check_handles(model, partial, "the partial handle set")
    target = target_tensor(partial, model_device(model))
    z_a = encode(model, [partial])
    z0 = _starts(model, z_a, cfg)
    with torch.no_grad():
        _, e0, _, cov0 = Coverage(model, target)(z0)
    fit = optimise(model, z0, target, lambda z, e: cfg.gamma * e.sum(dim=1), cfg.optimiser)
    objective = fit.coverage + cfg.gamma * fit.existence.sum(dim=1)
    md, mt = match_distance(fit.dist, fit.existence), matches(fit.dist, fit.existence)
    metas = [
        {
            "app": "complete",
            "gamma": cfg.gamma,
            "start": "encoding" if k == 0 else ("prior" if model.kind == "vae" else "encoding+noise"),
            "seed": cfg.seed,
            "steps": cfg.optimiser.steps,
            "lr": cfg.optimiser.lr,
            "coverage": float(fit.coverage[k]),
            "coverage_start": float(cov0[k]),
            "existence_sum_start": float(e0[k].sum()),
            "match_distance": md[k],
            "matches": mt[k],
            "objective": float(objective[k]),
            "seconds": round(fit.seconds, 4),
        }
        for k in range(len(z0))
    ]
    out = to_handlesets(model, fit.params, fit.existence, partial, metas)
    for h in out:
        h.meta.update(summary(h))
    order = sorted(range(len(out)), key=lambda k: metas[k]["objective"])
    for rank, k in enumerate(order):
        out[k].meta["proposal"] = rank + 1
    return [out[k] for k in order]


def edit(
    model: Any,
    original: HandleSet,
    edited: HandleSet,
    gamma: float = DEFAULT_EDIT_GAMMA,
    config: EditConfig | None = None,
) -> HandleSet:
    """The model's plausible shape for the user's ``edited`` version of ``original`` (eq. 7).

    ``meta`` holds ``coverage`` / ``coverage_start`` of the edited set, ``match_distance``,
    ``matches`` (result handle nearest to each edited handle), ``latent_shift`` ``||z* - z_A||``,
    ``existing``, ``existence_sum``, ``gamma`` and ``seconds``.
    """
    require_generative(model, "editing")
    cfg = (config or EditConfig(gamma=gamma)).validate()
    check_handles(model, original, "the original handle set")
    check_handles(model, edited, "the edited handle set")
    target = target_tensor(edited, model_device(model))
    z_a = encode(model, [original])
    with torch.no_grad():
        _, _, _, cov0 = Coverage(model, target)(z_a)

    def penalty(z: torch.Tensor, _e: torch.Tensor) -> torch.Tensor:
        return cfg.gamma * ((z - z_a).pow(2).sum(dim=1) + _NORM_EPS).sqrt()

    fit = optimise(model, z_a, target, penalty, cfg.optimiser)
    meta = {
        "app": "edit",
        "gamma": cfg.gamma,
        "steps": cfg.optimiser.steps,
        "lr": cfg.optimiser.lr,
        "coverage": float(fit.coverage[0]),
        "coverage_start": float(cov0[0]),
        "match_distance": match_distance(fit.dist, fit.existence)[0],
        "matches": matches(fit.dist, fit.existence)[0],
        "latent_shift": float((fit.z - z_a).norm()),
        "seconds": round(fit.seconds, 4),
    }
    (out,) = to_handlesets(model, fit.params, fit.existence, edited, [meta])
    out.meta.update(summary(out))
    return out
