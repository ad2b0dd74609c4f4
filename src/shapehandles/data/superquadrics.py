"""Superquadrics from part segmentations: each part's PCA cuboid, refined to its surface.

A part's PCA box (:mod:`shapehandles.data.cuboids`) fixes the axes and the starting centre
and sizes; which axis is local z (the one ``e1`` shapes) and the starting exponents are the
best of its three axes times a small grid of exponent pairs. A few
deterministic float64 L-BFGS iterations then minimise the mean squared radial distance
(:func:`shapehandles.kernels.superquadric.signed_distance`) of the part's surface samples
over the centre, the half-extents (``l0 * exp(s)``, always positive) and the exponents
(``0.1 + 1.8 * sigmoid(t)``, always in ``[0.1, 1.9]``). The largest by volume are kept, as
for cuboids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from shapehandles.data.cuboids import CuboidFitConfig, fit_pca_cuboid, keep_largest, part_faces
from shapehandles.handle_file import HandleSet
from shapehandles.handles import sample_triangles
from shapehandles.kernels import cuboid
from shapehandles.kernels import superquadric as sq

MIN_E, MAX_E = 0.1, 1.9
START_E = (0.3, 0.7, 1.2, 1.7)  # the exponent grid the fit starts from (its best pair)


@dataclass(frozen=True)
class SuperquadricFitConfig:
    """How parts become superquadrics: the PCA boxes they start from, then the refinement."""

    cuboids: CuboidFitConfig = CuboidFitConfig()  # max_cuboids bounds the superquadrics kept too
    samples: int = 1000  # surface samples per part
    steps: int = 40  # L-BFGS iterations per part (20 leave e off by up to 0.1)


def _logit_e(e: torch.Tensor) -> torch.Tensor:
    return torch.logit((e - MIN_E) / (MAX_E - MIN_E))


def _axis_choices(box: torch.Tensor) -> torch.Tensor:
    """The box ``(12,)`` with its axes cycled, ``(3, 12)``: the same box, but each of its axes
    in turn plays local z, the axis ``e1`` shapes (PCA's order says nothing about that)."""
    _, l, R = cuboid.split(box)
    rows = []
    for k in range(3):
        order = [(k + i) % 3 for i in range(3)]  # a cyclic shift keeps the frame right-handed
        rows.append(torch.cat([box[:3], l[order], R[:, order[0]], R[:, order[1]]]))
    return torch.stack(rows)


def _start(points: torch.Tensor, box: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The axis choice and ``START_E`` pair of least radial error: one batched evaluation, so
    L-BFGS starts near the right shape rather than crawling there from ``e = 1``."""
    grid = torch.tensor(START_E, dtype=torch.float64)
    e = torch.cartesian_prod(grid, grid)
    boxes = _axis_choices(box)
    cand = torch.cat([boxes.repeat_interleave(len(e), 0), e.repeat(len(boxes), 1)], dim=-1)
    best = int(sq.signed_distance(points, cand[:, None]).square().mean(-1).argmin())
    return boxes[best // len(e)], e[best % len(e)]


def fit_superquadric(points: np.ndarray, init_cuboid: np.ndarray, steps: int = 40) -> np.ndarray:
    """The superquadric ``(14,)`` with ``init_cuboid``'s axes (one of them as local z) of least
    mean squared radial distance to ``points (N, 3)`` (see the module docstring)."""
    p = torch.as_tensor(np.asarray(points), dtype=torch.float64)
    with torch.no_grad():
        box, e0 = _start(p, torch.as_tensor(np.asarray(init_cuboid), dtype=torch.float64))
        t0 = _logit_e(e0)
    x = torch.cat([torch.zeros(6, dtype=torch.float64), t0]).requires_grad_()  # centre shift, log scales, logits

    def params() -> torch.Tensor:
        e = MIN_E + (MAX_E - MIN_E) * torch.sigmoid(x[6:8])
        return torch.cat([box[:3] + x[:3], box[3:6] * torch.exp(x[3:6]), box[6:12], e])

    opt = torch.optim.LBFGS([x], lr=1.0, max_iter=steps, history_size=8, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-12, tolerance_change=1e-15)

    def closure() -> torch.Tensor:
        opt.zero_grad(set_to_none=True)
        loss = sq.signed_distance(p, params()).square().mean()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        return params().numpy()


def fit_part_superquadrics(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray,
    config: SuperquadricFitConfig = SuperquadricFitConfig(), seed: int = 0,
) -> tuple[HandleSet, int]:
    """One superquadric per label of a per-face segmentation; returns (the kept ones, the number of parts).

    Like :func:`shapehandles.data.cuboids.fit_part_cuboids`; ``seed`` draws the surface samples.
    """
    v = np.asarray(vertices, dtype=np.float64)
    box_cfg = config.cuboids
    box_cfg.check()
    parts = part_faces(np.asarray(faces, dtype=np.int64), labels, v, box_cfg)
    rows = []
    for i, f in enumerate(parts):
        box = fit_pca_cuboid(v, f, box_cfg.min_half_extent, box_cfg.ambiguity_ratio)
        pts = sample_triangles(v, f, config.samples, np.random.default_rng([seed, i]))  # area-weighted
        rows.append(fit_superquadric(pts, box, config.steps))
    params = np.asarray(rows).reshape(-1, sq.NUM_PARAMS)
    volumes = sq.volume(torch.as_tensor(params)).numpy()
    kept = keep_largest(params, box_cfg.max_cuboids, volumes)
    return HandleSet("superquadric", kept, meta={"method": "pca+radial", "parts": len(parts)}), len(parts)
