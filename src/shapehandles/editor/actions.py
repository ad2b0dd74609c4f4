"""The editor's model-driven actions: a VAE checkpoint plus :mod:`shapehandles.apps`.

Kept apart from the widgets so that the editor runs without a model, and so that the one
place that knows the applications layer's calling conventions is this file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS, HandleSet


WARM_UP_STEPS = 2  # enough to run every part of a model call once


@dataclass
class ModelActions:
    """Adapt / sample / complete with one loaded generative model (a VAE or auto-encoder)."""

    model: Any
    edit_gamma: float
    complete_gamma: float

    @classmethod
    def load(cls, checkpoint: str | Path, handle_type: str | None = None) -> "ModelActions":
        """Load ``checkpoint``; refuse a parser, or a model of another handle type than ``handle_type``."""
        from shapehandles import apps
        from shapehandles.apps.latent import type_name
        from shapehandles.apps.outputs import load_model

        if not Path(checkpoint).exists():
            raise ShapeHandlesError(f"checkpoint not found: {checkpoint}")
        model = load_model(checkpoint, "the editor's model actions")
        if handle_type is not None and type_name(model) != handle_type:
            raise ShapeHandlesError(
                f"checkpoint {checkpoint} generates {type_name(model)} handles, the file holds {handle_type} handles"
            )
        return cls(model, apps.DEFAULT_EDIT_GAMMA, apps.DEFAULT_COMPLETE_GAMMA)

    def warm_up(self, handles: HandleSet) -> None:
        """A throw-away adapt of ``handles`` (or of a sample when none exists), two optimiser steps
        long: the first model call of a process pays for lazy imports and first-use set-up (most
        of its 9.9 s cold for the demo's VAE), and a user's first click should not."""
        from shapehandles import apps

        shape = handles if (handles.existence > EXISTS).any() else self.sample(seed=0)
        config = apps.EditConfig(gamma=self.edit_gamma, optimiser=apps.OptimiserConfig(steps=WARM_UP_STEPS))
        apps.edit(self.model, shape, shape, config=config)

    def adapt(self, original: HandleSet, edited: HandleSet, gamma: float | None = None) -> HandleSet:
        """``z* = argmin C(z, A') + gamma ||z - z_A||``, decoded (paper Eq. 7)."""
        from shapehandles import apps

        return apps.edit(self.model, original, edited, gamma=self.edit_gamma if gamma is None else gamma)

    def sample(self, seed: int) -> HandleSet:
        """One shape decoded from ``z ~ N(0, I)`` (seeded)."""
        from shapehandles import apps

        return apps.sample(self.model, 1, seed=seed)[0]

    def complete(self, partial: HandleSet, gamma: float | None = None) -> HandleSet:
        """The best completion of ``partial`` (paper Eq. 6)."""
        from shapehandles import apps

        return apps.complete(self.model, partial, gamma=self.complete_gamma if gamma is None else gamma)[0]
