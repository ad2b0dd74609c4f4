"""Parsing with a parser checkpoint without importing torch (``shapehandles parse``).

:func:`load_parser` reads a checkpoint's model weights as numpy arrays and runs the network in
numpy (:class:`~shapehandles.models.numpy_parser.NumpyParser`); :meth:`NumpyParserModel.parse_points`
gives what :meth:`shapehandles.inference.LoadedModel.parse_points` gives, from the same seeded
resampling (:func:`parser_input`). The torch model remains the one that trains, encodes, samples
and runs on a GPU.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet
from shapehandles.handles import HandleType, get_handle_type
from shapehandles.models import ModelConfig
from shapehandles.models import checkpoint as ckpt_file
from shapehandles.models.numpy_parser import NumpyParser

MIN_POINTS = 16


def parser_input(points: np.ndarray, num_points: int, seed: int, normalize: bool) -> tuple[np.ndarray, Frame | None]:
    """Checked points resampled (seeded) to ``num_points``, brought into the canonical frame first
    with ``normalize`` (then also that frame, which maps handles back to the input's coordinates)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeHandlesError(f"expected points of shape (N, 3), got {pts.shape}")
    if len(pts) < MIN_POINTS:
        raise ShapeHandlesError(f"too few points to parse: {len(pts)} (need at least {MIN_POINTS})")
    if not np.all(np.isfinite(pts)):
        raise ShapeHandlesError("points contain NaN or infinite coordinates")
    frame = None
    if normalize:
        from shapehandles.data.meshes import normalise

        pts, frame = normalise(pts)
    rng = np.random.default_rng(seed)
    return pts[rng.choice(len(pts), num_points, replace=len(pts) < num_points)], frame


def handle_set(handle_type: HandleType, params: np.ndarray, existence: np.ndarray, path: Path, preset: str) -> HandleSet:
    """One network output ``params (N, D)``, ``existence (N,)`` as a handle set naming its checkpoint."""
    e = np.clip(np.asarray(existence, dtype=np.float64), 0.0, 1.0)
    meta = {"checkpoint": str(path), "preset": preset}
    return HandleSet(handle_type.name, np.asarray(params, dtype=np.float64), e, meta=meta)


class ConfigView:
    """What a loaded model's ``config`` says, for the torch and the numpy model alike."""

    config: ModelConfig

    @property
    def handle_type(self) -> HandleType:
        return get_handle_type(self.config.handle_type)

    @property
    def kind(self) -> str:
        return self.config.kind


@dataclass
class NumpyParserModel(ConfigView):
    """A parser checkpoint loaded for numpy inference: its config, network, path and preset."""

    config: ModelConfig
    network: NumpyParser
    path: Path
    preset: str = "custom"

    def parse_points(self, points: np.ndarray, seed: int = 0, normalize: bool = True) -> HandleSet:
        """Handles for one point cloud ``(N, 3)``, as :meth:`shapehandles.inference.LoadedModel.parse_points`."""
        pts, frame = parser_input(points, self.config.num_points, seed, normalize)
        params, existence = self.network(pts[None])
        hs = handle_set(self.handle_type, params[0], existence[0], self.path, self.preset)
        hs.frame = frame if frame is not None else Frame()
        return hs


def load_parser(path: str | os.PathLike) -> NumpyParserModel:
    """A parser checkpoint (file or run folder) for numpy inference, with one clear line for any problem."""
    ck = ckpt_file.read(path, framework="numpy")
    config = ck.model_config()
    if config.kind != "parser":
        raise ShapeHandlesError(f"{ck.path}: a {config.kind} checkpoint encodes handle sets, not point clouds")
    try:
        network = NumpyParser(config, ck.weights)
    except ShapeHandlesError as e:
        raise ShapeHandlesError(f"{ck.path}: {e}") from None
    return NumpyParserModel(config, network, ck.path, ck.preset)
