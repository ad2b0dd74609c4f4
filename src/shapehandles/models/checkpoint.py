"""The checkpoint file as inference reads it: weights, the config's JSON, the format version.

``checkpoint.safetensors`` holds tensors ``model/<key>`` (and training's ``optim/...``, ``rng/torch``)
with metadata ``format``, ``config`` (JSON) and ``state`` (JSON). Version 2 nests the config
(``{"model": {...}, "loss": {...}, "optim": {...}, ...}``); version 1 wrote it flat, and is still
read. Training's side (state, optimizer, resume) is :mod:`shapehandles.train.checkpoint`; this
module needs no training code. No pickle anywhere: loading an untrusted file runs no code.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shapehandles.errors import ShapeHandlesError
from shapehandles.models.config import ModelConfig, legacy_fields

if TYPE_CHECKING:
    import numpy as np
    import torch

FORMAT = "shapehandles-checkpoint/2"
FORMATS = {"shapehandles-checkpoint/1": 1, FORMAT: 2}  # readable formats -> version
FILENAME = "checkpoint.safetensors"


@dataclass
class CheckpointFile:
    """A checkpoint's raw parts: its tensors, metadata and the config as a JSON object."""

    path: Path
    version: int
    config: dict[str, Any]
    meta: dict[str, str]
    tensors: dict[str, torch.Tensor] | dict[str, np.ndarray]

    @property
    def preset(self) -> str:
        return str(self.config.get("preset", "custom"))

    @property
    def weights(self) -> dict[str, torch.Tensor] | dict[str, np.ndarray]:
        return {k[len("model/") :]: v for k, v in self.tensors.items() if k.startswith("model/")}

    def model_config(self) -> ModelConfig:
        """The network's config, from the nested (v2) or flat (v1) config."""
        obj = self.config.get("model", {}) if self.version >= 2 else self.config
        names = ModelConfig.__dataclass_fields__
        try:
            return ModelConfig(**{**legacy_fields(obj), **{k: v for k, v in obj.items() if k in names}}).validate()
        except (AttributeError, TypeError) as e:
            raise ShapeHandlesError(f"{self.path}: checkpoint metadata is damaged ({e})") from None


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint file, or a run folder holding one."""
    p = Path(path)
    if p.is_dir():
        p = p / FILENAME
    if not p.exists():
        raise ShapeHandlesError(f"checkpoint not found: {p}")
    return p


def read(path: str | os.PathLike, framework: str = "pt") -> CheckpointFile:
    """Read a checkpoint (or the one in a run folder), with one clear line for any problem: all its
    tensors as torch tensors (``framework="pt"``), or only the model's as numpy arrays (``"numpy"``:
    inference without importing torch)."""
    from safetensors import safe_open

    p = resolve(path)
    try:
        with safe_open(str(p), framework=framework) as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys() if framework == "pt" or k.startswith("model/")}
    except Exception as e:  # noqa: BLE001 - safetensors raises several types for damaged files
        raise ShapeHandlesError(f"{p}: not a readable checkpoint (truncated or corrupt: {e})") from None
    version = FORMATS.get(meta.get("format", ""))
    if version is None:
        raise ShapeHandlesError(f"{p}: not a shapehandles checkpoint (format {meta.get('format')!r}, want {FORMAT!r})")
    try:
        config = json.loads(meta["config"])
    except (KeyError, json.JSONDecodeError) as e:
        raise ShapeHandlesError(f"{p}: checkpoint metadata is damaged ({e})") from None
    if not isinstance(config, dict):
        raise ShapeHandlesError(f"{p}: checkpoint metadata is damaged (config is not a JSON object)")
    if not any(k.startswith("model/") for k in tensors):
        raise ShapeHandlesError(f"{p}: checkpoint holds no model weights")
    return CheckpointFile(p, version, config, meta, tensors)


def load_weights(model: torch.nn.Module, weights: dict[str, torch.Tensor], path: Path) -> None:
    """Load ``weights`` into ``model``, with a clear error when they do not fit it."""
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        raise ShapeHandlesError(f"{path}: weights do not fit the model ({first})") from None
