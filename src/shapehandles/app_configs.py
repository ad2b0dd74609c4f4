"""The applications' settings (latent optimiser, completion, editing), torch-free.

Apart from :mod:`shapehandles.apps` so that ``complete --help`` and ``edit --help`` read their
defaults without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapehandles.errors import ShapeHandlesError

DEFAULT_COMPLETE_GAMMA = 0.01
DEFAULT_EDIT_GAMMA = 0.1


@dataclass
class OptimiserConfig:
    """Gradient descent on the latent code (Adam). 200 steps take well under a second on a CPU."""

    steps: int = 200
    """Adam iterations on z."""
    lr: float = 0.05
    """Adam's learning rate on z (codes are O(1) per coordinate for the VAE)."""
    threads: int = 1
    """torch threads during the loop (0: leave torch's setting). The problems are tiny (a few
    codes of a few hundred numbers), so on a busy CPU the thread pool's hand-offs cost more
    than the arithmetic; see benchmarks/bm_apps.py."""

    def validate(self) -> "OptimiserConfig":
        if self.steps < 0:
            raise ShapeHandlesError(f"--steps must be non-negative, got {self.steps}")
        if not (self.lr > 0 and np.isfinite(self.lr)):
            raise ShapeHandlesError(f"--lr must be a positive number, got {self.lr}")
        if self.threads < 0:
            raise ShapeHandlesError(f"threads must be non-negative, got {self.threads}")
        return self


@dataclass
class CompleteConfig:
    """Handle completion (eq. 6). ``gamma`` and the start spread are ours; the paper gives none."""

    gamma: float = DEFAULT_COMPLETE_GAMMA
    """Weight of sum_i e_i(z): larger -> fewer handles (0: only coverage matters)."""
    proposals: int = 4
    """K: proposal 1 starts at the partial set's own code, the others at z ~ N(0, spread^2 I)."""
    spread: float = 1.0
    """Std of the random starts (for an auto-encoder: of the noise added to the partial set's code)."""
    seed: int = 0
    optimiser: OptimiserConfig = field(default_factory=OptimiserConfig)

    def validate(self) -> "CompleteConfig":
        if not self.gamma >= 0:
            raise ShapeHandlesError(f"--gamma must be non-negative, got {self.gamma}")
        if self.proposals < 1:
            raise ShapeHandlesError(f"--proposals must be at least 1, got {self.proposals}")
        if not self.spread >= 0:
            raise ShapeHandlesError(f"--spread must be non-negative, got {self.spread}")
        self.optimiser.validate()
        return self


@dataclass
class EditConfig:
    """Shape editing (eq. 7); starts at ``z_A``. ``gamma`` is ours; the paper gives none."""

    gamma: float = DEFAULT_EDIT_GAMMA
    """Weight of ||z - z_A||: larger -> closer to the original, smaller -> closer to the edit."""
    optimiser: OptimiserConfig = field(default_factory=OptimiserConfig)

    def validate(self) -> "EditConfig":
        if not self.gamma >= 0:
            raise ShapeHandlesError(f"--gamma must be non-negative, got {self.gamma}")
        self.optimiser.validate()
        return self
