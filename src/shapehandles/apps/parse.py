"""Parsing a shape's surface points as ``shapehandles parse`` does, in one place for the CLI, the
demo and the benchmarks: turn the input's up axis to +Y, normalise, parse, optionally refine
(:mod:`shapehandles.apps.refine`); the handles' frame maps back to the input's own coordinates.

With ``views > 1`` the parser also sees the canonical points mirrored across x = 0 and turned by
even steps about +Y (:func:`view_maps`: what ``--augment-mirror`` / ``--augment-rotate`` trained
it on); each view's handles are mapped back and the set with the lowest refinement objective
(coverage + precision on the input's own points) is kept (test-time augmentation, ours).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet


@dataclass
class Parsed:
    """The plain parse, its refinement (None without one) and the seconds each took."""

    handles: HandleSet
    refined: HandleSet | None = None
    seconds: dict[str, float] = field(default_factory=dict)


MAX_VIEWS = 32


def view_maps(count: int) -> list[np.ndarray]:
    """``count`` orthogonal maps of the canonical frame: ``t = ceil(count / 2)`` turns about +Y,
    evenly spaced from the identity, each followed by its mirror across x = 0 (8: the quarter
    turns, each mirrored; the first is always the identity, the second its mirror)."""
    if not 1 <= count <= MAX_VIEWS:
        raise ShapeHandlesError(f"views must be 1 to {MAX_VIEWS}, got {count}")
    mirror = np.diag([-1.0, 1.0, 1.0])
    angles = 2 * np.pi * np.arange(-(-count // 2)) / -(-count // 2)
    turns = [np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]]) for a in angles]
    return [m for r in turns for m in (r, r @ mirror)][:count]


def best_view(model, canonical: np.ndarray, views: int, seed: int, settings) -> HandleSet:
    """The parse of canonical points ``(P, 3)`` under each of the first ``views`` maps, mapped
    back, whose existing handles score lowest on the refinement objective of ``settings`` (a
    :class:`~shapehandles.apps.refine.RefineSettings`); ``meta.views`` records each view's score."""
    from shapehandles.apps.refine import objective_on
    from shapehandles.handle_file import EXISTS
    from shapehandles.threads import torch_threads

    ht = model.handle_type
    objective = objective_on(ht, canonical, settings)
    best, chosen, scores = None, 0, []
    with torch_threads(1):  # small tensors, as in refine_handles
        for i, m in enumerate(view_maps(views)):
            hs = model.parse_points(canonical @ m.T, seed=seed, normalize=False)
            hs.params = np.asarray(ht.transform(hs.params, m.T, 1.0, np.zeros(3)), dtype=np.float64)
            scores.append(objective(hs.params[hs.existence > EXISTS]))
            if best is None or scores[i] < scores[chosen]:  # the first of equals (all infinite: no handles)
                best, chosen = hs, i
    best.meta["views"] = {"tried": views, "chosen": chosen, "objectives": [v if np.isfinite(v) else None for v in scores]}
    return best


def parse_surface(model, points: np.ndarray, up: str | np.ndarray = "y", *, seed: int = 0, refine=None,
                  front: str | None = None, views: int = 1) -> Parsed:
    """Parse ``points (P, 3)`` (the input's coordinates) with a loaded parser ``model``.

    ``up`` is an ``--up`` value (an axis or ``auto``) or the proper 3x3 rotation ``Q`` taking the
    input to +Y up; ``front`` (a name of :data:`shapehandles.orient.front.FRONT_NAMES`, or None to
    keep the input's) is the way the model's training shapes faced: the upright input is turned
    about +Y so that its estimated front faces it. ``refine`` is a
    :class:`~shapehandles.apps.refine.RefineSettings` (None: no refinement). The refined set's
    ``meta.refine`` holds the refinement's summary. ``views`` (1 to :data:`MAX_VIEWS`) parses that
    many views of the input and keeps the best (:func:`best_view`, scored with ``refine``'s settings
    or the defaults).
    """
    from shapehandles.data.meshes import normalise, up_rotation

    t0 = time.perf_counter()
    q = np.asarray(up, dtype=np.float64) if not isinstance(up, str) else up_rotation(up, points)
    if front is not None:
        from shapehandles.orient.front import FRONT_NAMES, estimate_front, yaw

        q = yaw(FRONT_NAMES.index(front)) @ estimate_front(points @ q.T, seed=seed).turn @ q
    turned = points if np.array_equal(q, np.eye(3)) else points @ q.T
    canonical, frame = normalise(turned)
    if views == 1:  # checked by view_maps otherwise
        parsed = Parsed(model.parse_points(canonical, seed=seed, normalize=False))
    else:
        from shapehandles.apps.refine import RefineSettings

        parsed = Parsed(best_view(model, canonical, views, seed, refine or RefineSettings(seed=seed)))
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
