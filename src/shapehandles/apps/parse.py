"""Parsing a shape's surface points as ``shapehandles parse`` does, in one place for the CLI, the
demo and the benchmarks: turn the input's up axis to +Y, normalise, parse, optionally refine
(:mod:`shapehandles.apps.refine`); the handles' frame maps back to the input's own coordinates.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from shapehandles.handle_file import HandleSet


@dataclass
class Parsed:
    """The plain parse, its refinement (None without one) and the seconds each took."""

    handles: HandleSet
    refined: HandleSet | None = None
    seconds: dict[str, float] = field(default_factory=dict)


def parse_surface(model, points: np.ndarray, up: str | np.ndarray = "y", *, seed: int = 0, refine=None,
                  front: str | None = None) -> Parsed:
    """Parse ``points (P, 3)`` (the input's coordinates) with a loaded parser ``model``.

    ``up`` is an ``--up`` value (an axis or ``auto``) or the proper 3x3 rotation ``Q`` taking the
    input to +Y up; ``front`` (a name of :data:`shapehandles.orient.front.FRONT_NAMES`, or None to
    keep the input's) is the way the model's training shapes faced: the upright input is turned
    about +Y so that its estimated front faces it. ``refine`` is a
    :class:`~shapehandles.apps.refine.RefineSettings` (None: no refinement). The refined set's
    ``meta.refine`` holds the refinement's summary.
    """
    from shapehandles.data.meshes import normalise, up_rotation

    t0 = time.perf_counter()
    q = np.asarray(up, dtype=np.float64) if not isinstance(up, str) else up_rotation(up, points)
    if front is not None:
        from shapehandles.orient.front import FRONT_NAMES, estimate_front, yaw

        q = yaw(FRONT_NAMES.index(front)) @ estimate_front(points @ q.T, seed=seed).turn @ q
    turned = points if np.array_equal(q, np.eye(3)) else points @ q.T
    canonical, frame = normalise(turned)
    parsed = Parsed(model.parse_points(canonical, seed=seed, normalize=False))
    t1 = time.perf_counter()
    parsed.seconds["parse"] = t1 - t0
    if refine is not None:
        from shapehandles.apps.refine import refine_handles

        parsed.refined, summary = refine_handles(parsed.handles, canonical, refine)
        parsed.refined.meta["refine"] = summary
        parsed.seconds["refine"] = time.perf_counter() - t1
    for hs in (parsed.handles, parsed.refined):
        if hs is not None:
            hs.frame = frame.then(q.T)
    return parsed
