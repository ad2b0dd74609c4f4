"""The shipped front estimator: which horizontal axis of an upright shape its front faces.

Once a shape stands +Y up (``--up``), four axis directions are left for its front: +Z, +X, -Z, -X
(:data:`FRONTS`). For each, the shape is turned about +Y so that direction faces +Z and seen from the
side: a :data:`BINS` x :data:`BINS` histogram of its points over (depth, height) and, per depth
slab, the mean distance sideways (``|x|``, so a mirror changes nothing). The same small MLPs as the
up axis (:class:`shapehandles.orient.estimator.UpScorer`, weights in ``front_weights.safetensors``
beside this file, config in its metadata) score the four views and a softmax picks one. A quarter
turn of the input about +Y permutes the four views exactly, so the answer turns with the shape.

The canonical front is +Z: procedural shapes, TOSCA's animals turned with ``--up z`` and the
renders' ``front`` view face it. COSEG's chairs face +X, so models trained on them (the shipped
chair parsers) say so in their model card's ``front`` (:mod:`shapehandles.pretrained`), and
``parse --front auto`` turns a shape's front to the model's. A front is defined for chairs (the
seat's open side), animals (the head) and airplanes (the nose); a table's or a stool's is arbitrary.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.orient.estimator import UpScorer, normalise_points, read_weights, subsample

WEIGHTS = Path(__file__).with_name("front_weights.safetensors")
FORMAT = "shapehandles-front/1"
BINS = 12
SIZE = BINS * BINS + BINS
FRONT_NAMES = ("z", "x", "-z", "-x")
FRONTS = np.array([(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0)])


def yaw(quarter_turns: int) -> np.ndarray:
    """The rotation by ``quarter_turns`` x 90 degrees about +Y that takes +Z to +X (one turn), so
    :data:`FRONTS` ``[k]`` is ``yaw(k) @ +Z``."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=np.float64)


def front_profiles(points: np.ndarray) -> np.ndarray:
    """``(4, SIZE)`` float32 side views of normalised, upright ``points`` ``(N, 3)``, one per
    candidate front (:data:`FRONTS` order), each with that candidate turned to face +Z."""
    p = np.asarray(points, dtype=np.float64)
    edges = np.linspace(-1.0, 1.0, BINS + 1)
    rows = []
    for k in range(4):
        q = p @ yaw(k)  # row vectors: q = yaw(k)^T p, so FRONTS[k] -> +Z
        depth = np.clip(np.digitize(q[:, 2], edges) - 1, 0, BINS - 1)
        height = np.clip(np.digitize(q[:, 1], edges) - 1, 0, BINS - 1)
        view = np.bincount(depth * BINS + height, minlength=BINS * BINS) / len(q)
        count = np.bincount(depth, minlength=BINS)
        side = np.bincount(depth, weights=np.abs(q[:, 0]), minlength=BINS) / np.maximum(count, 1)
        rows.append(np.concatenate([view, side]))
    return np.stack(rows).astype(np.float32)


@dataclass(frozen=True)
class FrontEstimate:
    """The estimated front (a name of :data:`FRONT_NAMES`, in the upright frame), its
    probability and all four."""

    front: str
    confidence: float
    probabilities: np.ndarray  # (4,), FRONTS order

    @property
    def turn(self) -> np.ndarray:
        """The rotation about +Y taking the estimated front to +Z."""
        return yaw(FRONT_NAMES.index(self.front)).T


@functools.lru_cache(maxsize=2)
def load_front(path: str | Path = WEIGHTS) -> tuple[UpScorer, dict]:
    """The ensemble of a front weights file (safetensors, config in its metadata) and its config."""
    p = Path(path)
    state, config = read_weights(p, "front")
    if config.get("format") != FORMAT:
        raise ShapeHandlesError(f"{p} is not a {FORMAT} weights file")
    try:
        return UpScorer(state, int(config["members"]), tuple(config["widths"]), SIZE), config
    except (KeyError, TypeError, ValueError):
        raise ShapeHandlesError(f"{p}: its tensors do not match its config") from None


def estimate_front(upright: np.ndarray, seed: int = 0, weights: str | Path = WEIGHTS) -> FrontEstimate:
    """The front of a shape given by surface points already turned +Y up (any position and scale);
    more points than the network takes are subsampled, seeded by ``seed``."""
    model, config = load_front(weights)
    p = normalise_points(subsample(upright, int(config["points"]), seed), "the front")
    probs = model(front_profiles(p)[None])[0].astype(np.float64)
    k = int(np.argmax(probs))
    return FrontEstimate(FRONT_NAMES[k], float(probs[k]), probs)
