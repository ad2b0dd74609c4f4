"""One mesh in, up to K primitives out: targets, split-and-fit, joint refinement, pruning, polish."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from shapehandles.fitting.init import initial_params
from shapehandles.fitting.refine import Progress, RefineConfig, occupancy_iou, prune, refine
from shapehandles.fitting.targets import make_targets

KINDS = ("cuboid", "superquadric")


@dataclass(frozen=True)
class FitConfig:
    """Everything the fit's result depends on (with the mesh)."""

    max_handles: int = 16
    resolution: int = 60  # voxel cells along the longest side (decomposition): 40 lost thin wings (docs/fit.md)
    n_points: int = 40_000  # labelled occupancy points (half uniform, half near the surface)
    refine: RefineConfig = field(default_factory=RefineConfig)
    polish_steps: int = 60  # refinement steps again after pruning
    prune_tolerance: float = 0.005  # IoU the pruning may give up, on the labelled points
    seed: int = 0


def fit_mesh(
    vertices: np.ndarray, faces: np.ndarray, kind: str, config: FitConfig = FitConfig(), progress: Progress = iter
) -> tuple[np.ndarray, dict]:
    """Fit ``kind`` primitives to a canonical mesh: parameters ``(K, D)`` and a summary of the run."""
    targets = make_targets(vertices, faces, config.resolution, config.n_points, seed=config.seed)
    start = initial_params(targets, kind, config.max_handles)
    params = refine(start, kind, targets, replace(config.refine, seed=config.seed), progress)
    before = occupancy_iou(params, kind, targets)
    params = prune(params, kind, targets, config.prune_tolerance)
    if config.polish_steps and len(params) < len(start):
        polish = replace(config.refine, steps=config.polish_steps, tau_start=config.refine.tau_end, seed=config.seed + 1)
        params = refine(params, kind, targets, polish, progress)
    summary = {"initial": len(start), "kept": len(params), "fit_iou_before_pruning": before,
               "fit_iou": occupancy_iou(params, kind, targets)}
    return params, summary
