"""What the demo does and how much of it: :class:`DemoConfig` (its flags) and :class:`Schedule`. Torch-free."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from shapehandles.errors import ShapeHandlesError


@dataclass(frozen=True)
class Schedule:
    """How much work the demo does; the paper's schedule is 2 x 5,000 iterations per model."""

    shapes: int
    sphere_meshes: int
    vae_iterations: int
    parser_iterations: int
    parser_points: int
    parser_batch: int
    shipped_per_category: int  # held-out meshes per shipped model category ...
    shipped_meshes: int  # ... and in all; each is parsed and refined (default steps) by every model of its category


FULL = Schedule(shapes=400, sphere_meshes=12, vae_iterations=1500, parser_iterations=600, parser_points=512, parser_batch=16,
                shipped_per_category=2, shipped_meshes=8)
QUICK = Schedule(shapes=80, sphere_meshes=2, vae_iterations=150, parser_iterations=60, parser_points=256, parser_batch=16,
                 shipped_per_category=2, shipped_meshes=2)


@dataclass
class DemoConfig:
    """The demo's flags (``shapehandles demo --help``); unset counts come from the (quick) schedule."""

    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("demo_out")
    """folder for everything the demo writes (a rerun resumes what is there)."""
    quick: bool = False
    """about 2 minutes instead of about 10, with a much shorter schedule."""
    source: Literal["procedural", "psb"] = "procedural"
    """the embedded procedural shapes, or the Princeton benchmark meshes (needs --root or ../shared/data)."""
    root: Path | None = None
    """the source's data folder."""
    shapes: int | None = None
    """procedural shapes to generate (default 400; quick 80)."""
    vae_iterations: int | None = None
    """VAE iterations per stage (default 1500; quick 150; the paper 5000)."""
    parser_iterations: int | None = None
    """parser iterations per stage (default 600; quick 60; the paper 5000)."""
    sphere_meshes: int | None = None
    """shapes that also get sphere-mesh supervision (default 12; quick 2)."""
    seed: int = 0
    """seed of the shapes, the split, training and sampling."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """where to train (auto: the GPU when there is one)."""
    shipped: bool = True
    """also parse a few held-out real meshes with the shipped parsers (--no-shipped: only the training)."""

    def schedule(self) -> Schedule:
        """The (quick) schedule with this config's counts; a count below its minimum is one clear error."""
        base = QUICK if self.quick else FULL
        over = {k: v for k, v in (("shapes", self.shapes), ("vae_iterations", self.vae_iterations),
                                   ("parser_iterations", self.parser_iterations),
                                   ("sphere_meshes", self.sphere_meshes)) if v is not None}
        for k, v in over.items():
            least = 0 if k == "sphere_meshes" else 1
            if v < least:
                raise ShapeHandlesError(f"--{k.replace('_', '-')} must be at least {least}, got {v}")
        return dataclasses.replace(base, **over)
