"""Sampling ``z ~ prior`` and latent interpolation (paper Sec. 4.4, Fig. 7)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from shapehandles.apps.latent import check_handles, encode, require_generative, summary, to_handlesets
from shapehandles.apps.latent import prior as codes_from_prior
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet


def sample(model: Any, n: int = 16, seed: int = 0, temperature: float = 1.0, prior: str = "auto") -> list[HandleSet]:
    """``n`` handle sets decoded from ``z ~ prior`` at ``temperature``; the same seed gives the same sets.

    ``prior``: ``auto`` (the VAE's fitted prior if it has one, else ``N(0, I)``), ``fitted`` or
    ``standard`` (``N(0, I)``, the paper's). Each set's ``meta`` records the app, seed, index, the
    prior and its existing-handle count.
    """
    require_generative(model, "sampling")
    if n < 1:
        raise ShapeHandlesError(f"-n must be at least 1, got {n}")
    if not temperature > 0:
        raise ShapeHandlesError(f"--temperature must be positive, got {temperature}")
    z = codes_from_prior(model, n, seed, temperature, prior)
    used = model.resolve_prior(prior)
    with torch.no_grad():
        params, existence = model.decode(z)
    metas = [{"app": "sample", "seed": int(seed), "index": i, "temperature": float(temperature), "prior": used}
             for i in range(n)]
    out = to_handlesets(model, params, existence, None, metas)
    for h in out:
        h.meta.update(summary(h))
    return out


def interpolate(
    model: Any, a: HandleSet | None = None, b: HandleSet | None = None, steps: int = 8, seed: int = 0
) -> list[HandleSet]:
    """Decode ``(1 - alpha) z_a + alpha z_b`` for ``steps`` alphas from 0 to 1.

    ``z_a``, ``z_b`` encode ``a`` and ``b``; a missing end is drawn from the prior (seeded), as
    in the paper's figure. Handles appear and disappear along the path through the existence
    branch; every set keeps all ``N`` handles with their existence, and ``meta["alpha"]``.
    """
    require_generative(model, "interpolation")
    if steps < 2:
        raise ShapeHandlesError(f"--steps must be at least 2 (both ends), got {steps}")
    ends = codes_from_prior(model, 2, seed)
    for k, h in enumerate((a, b)):
        if h is not None:
            check_handles(model, h, "ab"[k].upper())
            ends[k] = encode(model, [h])[0]
    alphas = np.linspace(0.0, 1.0, steps)
    t = torch.as_tensor(alphas, dtype=ends.dtype, device=ends.device)[:, None]
    z = (1 - t) * ends[0] + t * ends[1]
    with torch.no_grad():
        params, existence = model.decode(z)
    source = {"a": "file" if a is not None else "prior", "b": "file" if b is not None else "prior"}
    metas = [{"app": "interpolate", "alpha": round(float(x), 6), "seed": int(seed), **source} for x in alphas]
    out = to_handlesets(model, params, existence, a if a is not None else b, metas)
    for h in out:
        h.meta.update(summary(h))
    return out
