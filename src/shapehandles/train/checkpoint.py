"""Training's checkpoints: one safetensors file holding weights, optimizer and RNG state, with JSON metadata.

Layout of ``checkpoint.safetensors`` (no pickle anywhere, so loading an untrusted file runs no code):

* tensors ``model/<state-dict key>`` (parameters and batch-norm buffers),
  ``optim/<i>/{step,exp_avg,exp_avg_sq}`` (Adam state of the stage's optimizer, ``i`` = parameter
  index in the stage's group) and ``rng/torch`` (the CPU generator's state);
* metadata ``format`` = ``shapehandles-checkpoint/2``, ``config`` (the resolved, nested
  :class:`TrainConfig` as JSON) and ``state`` (JSON: stage index, iterations done in it, global
  step, whether training completed, the optimizer's hyper-parameters).

Version-1 files (flat config) still load, and resume: their config reads as the nested one.
Reading the file is :mod:`shapehandles.models.checkpoint` (inference needs no training code).
One file means one atomic write (temporary file + rename, :mod:`shapehandles.atomic`): a crash or
SIGKILL leaves the previous checkpoint intact. Every problem on loading is one clear
:class:`ShapeHandlesError` line naming the file.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.models.checkpoint import FILENAME, FORMAT, load_weights, read
from shapehandles.train.config import RESUMABLE_FIELDS, TrainConfig


@dataclass
class TrainState:
    """Where training stands: ``stage`` index, iterations done in it, the global step count."""

    stage: int = 0
    iteration: int = 0
    step: int = 0
    complete: bool = False
    optimizer: dict[str, Any] = field(default_factory=dict)  # param_groups hyper-parameters


@dataclass
class Checkpoint:
    config: TrainConfig
    state: TrainState
    model: dict[str, torch.Tensor]
    optimizer: dict[str, torch.Tensor]  # optim/<i>/<name> -> tensor
    rng: torch.Tensor | None
    path: Path


def check_run_folder(out: Path, data: Sequence[Path], resume: bool, overwrite: bool) -> None:
    """Refuse to start a run that would silently replace another one, or write into one of its dataset folders.

    A folder holding a checkpoint is continued (``resume``) or replaced (``overwrite``), never
    replaced by default. It reads files only, so every rank can call it before the process
    group forms: a refusal stops each rank on its own, with nothing written.
    """
    from shapehandles.cli.guards import same_path

    if resume and overwrite:
        raise ShapeHandlesError("--resume continues the run in the folder and --overwrite replaces it: give one")
    for folder in data:
        if same_path(out, folder):
            raise ShapeHandlesError(f"run folder {out} is the dataset folder --data {folder}: choose another -o")
    ckpt = Path(out) / FILENAME
    if not resume and not overwrite and ckpt.exists():
        raise ShapeHandlesError(
            f"{out} already holds a run ({ckpt.name}): pass --resume to continue it or --overwrite to replace it"
        )


def optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Adam's per-parameter tensors keyed ``optim/<i>/<name>``, and its JSON-able hyper-parameters."""
    sd = opt.state_dict()
    tensors = {}
    for i, st in sd["state"].items():
        for name, t in st.items():
            tensors[f"optim/{i}/{name}"] = torch.as_tensor(t).detach().cpu().contiguous().clone()
    return tensors, {"param_groups": sd["param_groups"]}


def load_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], hyper: dict[str, Any]) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, t in tensors.items():
        _, i, name = key.split("/", 2)
        state.setdefault(int(i), {})[name] = t
    opt.load_state_dict({"state": state, "param_groups": hyper["param_groups"]})


def save(
    path: Path,
    config: TrainConfig,
    state: TrainState,
    model: torch.nn.Module,
    opt: torch.optim.Optimizer | None,
) -> Path:
    """Write the checkpoint atomically."""
    from safetensors.torch import save as st_save

    tensors = {f"model/{k}": v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    if opt is not None:
        ot, state.optimizer = optimizer_tensors(opt)
        tensors.update(ot)
    tensors["rng/torch"] = torch.get_rng_state()
    meta = {"format": FORMAT, "config": json.dumps(config.to_json()), "state": json.dumps(state.__dict__)}
    atomic.write_bytes(path, st_save(tensors, metadata=meta))
    return path


def load(path: str | os.PathLike) -> Checkpoint:
    """Read and check a checkpoint (or the one in a run folder), version 1 or 2."""
    f = read(path)
    try:
        config = TrainConfig.from_json(f.config, where=str(f.path))
        state = TrainState(**json.loads(f.meta["state"]))
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ShapeHandlesError(f"{f.path}: checkpoint metadata is damaged ({e})") from None
    optim = {k: v for k, v in f.tensors.items() if k.startswith("optim/")}
    return Checkpoint(config, state, f.weights, optim, f.tensors.get("rng/torch"), f.path)


def check_compatible(ckpt: Checkpoint, config: TrainConfig) -> None:
    """Refuse to resume from a checkpoint of another experiment (preset, model or schedule)."""
    a, b = ckpt.config.flat(), config.flat()
    diff = [k for k in a if k not in RESUMABLE_FIELDS and a[k] != b.get(k)]
    if diff:
        shown = ", ".join(f"{k}={a[k]!r} (run: {b.get(k)!r})" for k in diff[:4])
        raise ShapeHandlesError(f"{ckpt.path}: checkpoint does not match this run's config: {shown}")


def load_init(model: torch.nn.Module, config: TrainConfig) -> None:
    """Load ``config.init``'s weights into ``model`` (``train --init``): a checkpoint, a run folder or
    a shipped model's name; one clear line when its network is not ``config.model``. A VAE's prior
    is not taken over: this run fits its own to the codes of its data when it ends."""
    f = read(_init_path(config.init))
    theirs, ours = dataclasses.asdict(f.model_config()), dataclasses.asdict(config.model)
    diff = [k for k in ours if not k.startswith("prior_") and theirs[k] != ours[k]]
    if diff:
        shown = ", ".join(f"{k}={theirs[k]!r} (this run: {ours[k]!r})" for k in diff)
        raise ShapeHandlesError(f"--init {config.init}: its network differs from this run's: {shown}; "
                                "pass the same values (e.g. --hidden)")
    weights = {k: v.float() if v.is_floating_point() else v for k, v in f.weights.items() if not k.startswith("prior.")}
    weights.update({k: v for k, v in model.state_dict().items() if k.startswith("prior.")})  # unfitted
    load_weights(model, weights, f.path)


def _init_path(init: Path) -> Path:
    """A path as given, else the shipped model of that name, else one clear line."""
    if init.exists():
        return init
    from shapehandles.pretrained import describe, shipped

    models = shipped()
    for m in models:
        if m.name == str(init):
            return m.weights
    raise ShapeHandlesError(f"--init {init}: no such file, run folder or shipped model (shipped: {describe(models)})")


def load_model_state(model: torch.nn.Module, ckpt: Checkpoint) -> None:
    """Load the weights, with a clear error when they do not fit the model."""
    load_weights(model, ckpt.model, ckpt.path)
