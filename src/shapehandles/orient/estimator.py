"""The shipped up-axis estimator: which input axis points up, and the rotation that turns it to +Y.

The networks (trained as :class:`shapehandles.orient.model.UpEnsemble`, run here in numpy by
:class:`UpScorer`, so ``--up auto`` needs no torch; weights in ``weights.safetensors`` beside this
file, config in its metadata, no pickle) score the profiles (:mod:`shapehandles.orient.features`)
of the shape's surface points normalised like a mesh (bounding-box centre at the origin, farthest
point at distance 1), averaged over 24 slightly tilted copies of the points (:func:`tilt_orbit`).
Turning the input by one of the 24 axis rotations permutes the six scores exactly as it turns the
axes: the choice does not depend on how the shape arrived, only on the points sampled.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.orient.features import SIZE, profiles
from shapehandles.orient.rotations import up_vectors
from shapehandles.up_axis import UP_AXES, UP_ROWS

WEIGHTS = Path(__file__).with_name("weights.safetensors")
FORMAT = "shapehandles-orient/2"  # an ensemble; /1 held one network and still reads
SINGLE_FORMAT = "shapehandles-orient/1"
MIN_POINTS = 32
TILT_AXIS = (0.31, 0.52, 0.79)  # generic: its 24 images under the axis rotations are distinct


@dataclass(frozen=True)
class UpEstimate:
    """The estimated up axis (a name of :data:`UP_AXES`), its probability and all six."""

    up: str
    confidence: float
    probabilities: np.ndarray  # (6,), UP_AXES order

    @property
    def rotation(self) -> np.ndarray:
        """The proper rotation taking input coordinates to the canonical +Y-up ones."""
        return np.array(UP_ROWS[self.up], dtype=np.float64)

    @property
    def up_vector(self) -> np.ndarray:
        """The input-coordinates unit vector that points up."""
        return up_vectors()[UP_AXES.index(self.up)]


def normalise_points(points: np.ndarray, what: str = "the up axis") -> np.ndarray:
    """Bounding-box centre at the origin, farthest point at distance 1 (as :func:`shapehandles.data.meshes.normalise`);
    ``what`` is estimated from them, for the error line."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < MIN_POINTS:
        raise ShapeHandlesError(f"cannot estimate {what} from {len(p)} points (need at least {MIN_POINTS})")
    if not np.all(np.isfinite(p)):
        raise ShapeHandlesError(f"cannot estimate {what} of points with NaN or infinite coordinates")
    p = p - 0.5 * (p.min(0) + p.max(0))
    scale = float(np.linalg.norm(p, axis=1).max())
    if not scale > 0:
        raise ShapeHandlesError(f"cannot estimate {what} of points that all coincide")
    return p / scale


class UpScorer:
    """The ensemble of a weights file in numpy (inference; no torch import): ``(B, K, size)``
    profiles -> ``(B, K)`` the members' mean probabilities, as :class:`shapehandles.orient.model.UpEnsemble`
    computes them (its softmax). ``state`` keeps the file's tensors, keyed as that module names them."""

    def __init__(self, state: dict[str, np.ndarray], members: int, widths: tuple[int, ...], size: int = SIZE) -> None:
        if len(state) != 2 * members * (len(widths) + 1):
            raise ValueError(f"{len(state)} tensors for {members} members")
        self.state = state
        self.layers = [[(np.ascontiguousarray(state[f"members.{m}.score.{2 * j}.weight"].T), state[f"members.{m}.score.{2 * j}.bias"])
                        for j in range(len(widths) + 1)] for m in range(members)]
        for layers in self.layers:
            for (wt, b), (i, o) in zip(layers, zip((size, *widths), (*widths, 1))):
                if wt.shape != (i, o) or b.shape != (o,):
                    raise ValueError(f"a layer of shape {wt.shape}, want {(i, o)}")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        probs = []
        for layers in self.layers:
            h = np.asarray(x, dtype=np.float32)
            for j, (wt, b) in enumerate(layers):
                h = h @ wt + b
                h = np.maximum(h, np.float32(0.0)) if j < len(layers) - 1 else h
            logits = h[..., 0]
            e = np.exp(logits - logits.max(-1, keepdims=True))
            probs.append(e / e.sum(-1, keepdims=True))
        return np.mean(probs, axis=0)


def read_weights(path: str | Path, what: str = "orientation") -> tuple[dict[str, np.ndarray], dict]:
    """A weights file's float32 tensors and the config in its metadata, or one clear line."""
    from safetensors import safe_open

    p = Path(path)
    if not p.is_file():
        raise ShapeHandlesError(f"{what} weights not found: {p}")
    try:
        with safe_open(str(p), framework="numpy") as f:
            meta = f.metadata() or {}
            state = {k: f.get_tensor(k).astype(np.float32) for k in f.keys()}
        return state, json.loads(meta.get("config", "{}"))
    except Exception as e:  # noqa: BLE001 - a corrupt file can fail in safetensors or json
        raise ShapeHandlesError(f"cannot read {what} weights {p} ({type(e).__name__})") from None


@functools.lru_cache(maxsize=2)
def load_estimator(path: str | Path = WEIGHTS) -> tuple[UpScorer, dict]:
    """The ensemble of a weights file (safetensors, config in its metadata) and its config."""
    p = Path(path)
    state, config = read_weights(p)
    if config.get("format") == SINGLE_FORMAT:
        state, config = {f"members.0.{k}": t for k, t in state.items()}, {**config, "members": 1}
    elif config.get("format") != FORMAT:
        raise ShapeHandlesError(f"{p} is not a {FORMAT} weights file")
    try:
        return UpScorer(state, int(config["members"]), tuple(config["widths"])), config
    except (KeyError, TypeError, ValueError):
        raise ShapeHandlesError(f"{p}: its tensors do not match its config") from None


def tilt_orbit(degrees: float) -> np.ndarray:
    """``(24, 3, 3)``: a tilt by ``degrees`` about a generic axis, conjugated by each of the 24 axis
    rotations. The set is closed under those rotations, so averaging over it keeps the estimate
    exactly equivariant."""
    from shapehandles.orient.rotations import axis_angle, axis_rotations

    tilt = axis_angle(TILT_AXIS, degrees)
    g = axis_rotations()
    return g @ tilt @ g.transpose(0, 2, 1)


def up_probabilities(model: UpScorer, points: np.ndarray, tilt_degrees: float = 0.0) -> np.ndarray:
    """``(6,)`` probabilities of each input axis being up; with ``tilt_degrees``, the mean over the
    24 tilted copies of :func:`tilt_orbit` (the training tilted its shapes by up to 15 degrees)."""
    p = normalise_points(points)
    copies = [p] if not tilt_degrees else [normalise_points(p @ t.T) for t in tilt_orbit(tilt_degrees)]
    return model(np.stack([profiles(c) for c in copies])).mean(0).astype(np.float64)


def subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``points`` as ``(P, 3)`` float64, cut to a seeded ``n`` of them when there are more."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p[np.random.default_rng(seed).choice(len(p), n, replace=False)] if len(p) > n else p


def estimate_up(points: np.ndarray, seed: int = 0, weights: str | Path = WEIGHTS) -> UpEstimate:
    """The up axis of a shape given by surface points (any position, scale and axis rotation);
    more points than the network takes are subsampled, seeded by ``seed``."""
    model, config = load_estimator(weights)
    p = subsample(points, int(config["points"]), seed)
    probs = up_probabilities(model, p, float(config.get("tilt_orbit_degrees", 0.0)))
    k = int(np.argmax(probs))
    return UpEstimate(UP_AXES[k], float(probs[k]), probs)
