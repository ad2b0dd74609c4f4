"""Typed training configuration and the presets for the paper's experiments.

A :class:`TrainConfig` is one run (data, run folder, seed, device, ...) around three parts, as in
nerfstudio: ``model`` (:class:`~shapehandles.models.config.ModelConfig`, the network), ``loss``
(:class:`LossConfig`) and ``optim`` (:class:`OptimConfig`). On the command line every field is one
flat flag (``--num-handles``, ``--lr``, ...): the names are unique across the parts, and
:meth:`TrainConfig.replace` takes them flat too.

Defaults are the paper's (Sec. 3.2, 4): Adam at 1e-3, 5k iterations per alternating stage,
the distance-field similarity on a 4^3 probe grid, 30 cuboids / 50 sphere-triangles,
1024 input points and 1024 / 512 / 256-d codes for the parser / auto-encoder / VAE. The batch
size is not given in the paper; 32 is ours.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from shapehandles.errors import ShapeHandlesError
from shapehandles.loss_kinds import (
    BACKENDS, COVERAGES, DEFAULT_BACKEND, REGULARISERS, Backend, Coverage, Regulariser, Similarity,
)
from shapehandles.models.config import ModelConfig, legacy_fields

Precision = Literal["auto", "bf16", "fp32"]  # see shapehandles.train.precision
Schedule = Literal["alternating", "joint"]
LrDecay = Literal["none", "cosine"]
Objective = Literal["supervised", "unsupervised"]
OBJECTIVES: tuple[str, ...] = ("supervised", "unsupervised")
SECTIONS = ("model", "loss", "optim")


@dataclass
class LossConfig:
    """The training loss: the set losses' similarity and backend, and the VAE's regulariser."""

    objective: Objective = "supervised"
    """supervised: the set losses against the handle files; unsupervised: the shape's points
    against the primitives' union, no handles (parsers only; docs/training.md, "Unsupervised parsers")."""
    samples_per_face: int = 8
    """unsupervised: surface samples per box face of each primitive and step (6x per primitive)."""
    parsimony: float = 1e-3
    """unsupervised: beta of the parsimony term max(1 - sum e, 0) + beta sqrt(sum e)."""
    similarity: Similarity = "field"
    """field: the paper's distance-field similarity; l2: L2 on parameters (ablation)."""
    probes_per_axis: int = 4
    """The similarity's probe grid is this many points per axis over [-1, 1]^3 (paper: 4)."""
    backend: Backend = DEFAULT_BACKEND
    """What computes the set losses (shapehandles.loss_kinds): auto (numba on the CPU, torch
    elsewhere), torch, numba, or fused (the whole loss in numba on the CPU; trains measurably
    differently, docs/training.md)."""
    coverage: Coverage = "paper"
    """paper: eq. 4 as written (an uncovered target costs nothing, so joint training can switch
    every handle off); uncovered-cost: the chance that no handle exists pays the target's largest
    D (docs/training.md, "Coverage readings")."""
    vae_regulariser: Regulariser = "unbiased"
    """How the VAE's moment term is estimated: unbiased (at any batch size) or batch (one batch's
    covariance, as the paper writes it; it cannot reach its target when the batch is smaller than
    the code; docs/training.md, "The VAE's prior")."""
    vae_lambda: float = 0.1
    vae_c: float = 0.01


@dataclass
class OptimConfig:
    """The optimisation: schedule, length, batch and Adam's learning rate."""

    schedule: Schedule = "alternating"
    """alternating: stage 1 trains g_p on coverage, stage 2 g_e on P + C; joint: both on P + C."""
    iterations: int = 5000
    """Per stage; a joint run trains 2x this many iterations so both see the same updates."""
    batch_size: int = 32
    """Shapes per process and iteration (the global batch is this times the world size)."""
    lr: float = 1e-3
    lr_decay: LrDecay = "none"
    """none: Adam at a constant --lr (the paper); cosine: each stage's rate falls from --lr to 0 on a
    half cosine over its iterations (ours; docs/training.md, "The VAE's prior")."""


@dataclass
class TrainConfig:
    """One training run. ``preset`` names where the defaults came from."""

    preset: tyro.conf.Suppress[str] = "custom"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)

    data: tuple[Path, ...] = ()
    """Prepared dataset folder(s) (``shapehandles prepare``): ``--data A [B ...]``; several train on
    their union (one handle type, shape ids unique across them)."""
    split: str = "train"
    out: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None
    """Run folder: config, checkpoint, metrics and loss curve go here."""
    seed: int = 0
    """Initial weights, batches, point subsets and the VAE's noise all follow from it."""
    checkpoint_every: int = 500
    log_every: int = 10
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Precision = "auto"
    """Networks under bf16 autocast. auto: the parser's, where the CPU has AMX / AVX-512-BF16 or the
    GPU bf16; fp32 switches it off. Set losses and optimiser are always fp32 (docs/training.md)."""
    augment_rotate: bool = False
    """Turn each training shape (points and handles) by a random angle about the up axis +Y (ours; the paper has none)."""
    augment_mirror: bool = False
    """Mirror each training shape across the x = 0 plane half the time (ours; the paper has none)."""
    init: Path | None = None
    """Start from these weights instead of the seed's (fine-tuning, ours): a run folder, a checkpoint
    or a shipped model's name (``shapehandles models``); its network must be this config's."""

    def __post_init__(self) -> None:
        """One folder given as a plain path (``TrainConfig(data=path)``) becomes a 1-tuple; ``init``
        given as a string (a shipped model's name) a path."""
        self.data = data_folders(self.data)
        if self.init is not None:
            self.init = Path(self.init)

    def validate(self) -> "TrainConfig":
        """Raise one clear line for a value that cannot work."""
        self.model.validate()
        if self.loss.backend not in BACKENDS:
            raise ShapeHandlesError(f"unknown --backend {self.loss.backend!r}; use one of {', '.join(BACKENDS)}")
        if self.loss.coverage not in COVERAGES:
            raise ShapeHandlesError(f"unknown --coverage {self.loss.coverage!r}; use one of {', '.join(COVERAGES)}")
        if self.loss.vae_regulariser not in REGULARISERS:
            raise ShapeHandlesError(
                f"unknown --vae-regulariser {self.loss.vae_regulariser!r}; use one of {', '.join(REGULARISERS)}"
            )
        self._validate_objective()
        for name, value in (("iterations", self.optim.iterations), ("probes_per_axis", self.loss.probes_per_axis),
                            ("checkpoint_every", self.checkpoint_every), ("log_every", self.log_every)):
            if value < 1:
                raise ShapeHandlesError(f"--{name.replace('_', '-')} must be at least 1, got {value}")
        if self.optim.batch_size < 2:
            raise ShapeHandlesError(
                f"--batch-size must be at least 2 (batch norm needs two shapes), got {self.optim.batch_size}"
            )
        if self.optim.lr_decay not in ("none", "cosine"):
            raise ShapeHandlesError(f"unknown --lr-decay {self.optim.lr_decay!r}; use none or cosine")
        if not self.optim.lr > 0:
            raise ShapeHandlesError(f"--lr must be positive, got {self.optim.lr}")
        if self.loss.vae_c < 0 or self.loss.vae_lambda < 0:
            raise ShapeHandlesError("--vae-c and --vae-lambda must be non-negative")
        return self

    def _validate_objective(self) -> None:
        from shapehandles.kernels.surface import SAMPLERS

        loss = self.loss
        if loss.objective not in OBJECTIVES:
            raise ShapeHandlesError(f"unknown --objective {loss.objective!r}; use one of {', '.join(OBJECTIVES)}")
        if loss.objective != "unsupervised":
            return
        if self.model.kind != "parser":
            raise ShapeHandlesError(f"--objective unsupervised trains parsers only, not --kind {self.model.kind}")
        if self.model.handle_type not in SAMPLERS:
            raise ShapeHandlesError(
                f"--objective unsupervised needs {' or '.join(SAMPLERS)} handles, not {self.model.handle_type}"
            )
        if loss.samples_per_face < 1:
            raise ShapeHandlesError(f"--samples-per-face must be at least 1, got {loss.samples_per_face}")
        if not loss.parsimony >= 0:  # NaN too
            raise ShapeHandlesError(f"--parsimony must be non-negative, got {loss.parsimony}")

    def stages(self) -> list[str]:
        """Stage names in order: ``params`` then ``existence``, or one ``joint`` stage."""
        return ["params", "existence"] if self.optim.schedule == "alternating" else ["joint"]

    def stage_iterations(self) -> int:
        return self.optim.iterations if self.optim.schedule == "alternating" else 2 * self.optim.iterations

    def replace(self, **flat: Any) -> "TrainConfig":
        """A copy with fields changed by their flat (flag) names, e.g. ``replace(lr=1e-4, num_handles=8)``."""
        top = {f.name for f in dataclasses.fields(self)}
        parts: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
        kw: dict[str, Any] = {}
        for name, value in flat.items():
            section = _SECTION_OF.get(name)
            if section is not None:
                parts[section][name] = value
            elif name in top:
                kw[name] = value
            else:
                raise ShapeHandlesError(f"unknown config field {name!r}")
        for s, changed in parts.items():  # every section copied: the copy shares nothing mutable
            kw[s] = dataclasses.replace(kw.get(s, getattr(self, s)), **changed)
        return dataclasses.replace(self, **kw)

    def flat(self) -> dict[str, Any]:
        """Every field by its flag name (the sections' fields lifted to the top), JSON-able."""
        obj = self.to_json()
        out = {k: v for k, v in obj.items() if k not in SECTIONS}
        for s in SECTIONS:
            out.update(obj[s])
        return out

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["data"] = [str(d) for d in self.data]
        out["out"] = None if self.out is None else str(self.out)
        out["init"] = None if self.init is None else str(self.init)
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any], where: str = "config") -> "TrainConfig":
        """A config from ``to_json``'s nested form, or from the flat form of configs and checkpoints
        written before the sections (``fused_loss``: true is backend ``fused``, false ``auto``); a
        ``data`` of one folder or null (before several folders) reads as a 1-tuple or none."""
        if not isinstance(obj, dict):
            raise ShapeHandlesError(f"{where}: bad config (not a JSON object)")
        if not any(s in obj for s in SECTIONS):
            obj = _nest(obj)
        elif isinstance(obj.get("model"), dict) and obj["model"].get("kind") == "vae":
            # a VAE written before the prior and the unbiased regulariser reads as what it did
            obj = {**obj, "model": {**legacy_fields(obj["model"]), **obj["model"]}}
            if isinstance(obj.get("loss", {}), dict):
                obj["loss"] = {"vae_regulariser": "batch", **obj.get("loss", {})}
        unknown = sorted(set(obj) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ShapeHandlesError(f"{where}: unknown config field(s) {', '.join(unknown)}")
        kw = dict(obj)
        try:
            for s, part in _PARTS.items():
                if not isinstance(kw.get(s, {}), dict):
                    raise TypeError(f"{s} is not an object")
                sub = kw.get(s, {})
                bad = sorted(set(sub) - {f.name for f in dataclasses.fields(part)})
                if bad:
                    raise ShapeHandlesError(f"{where}: unknown config field(s) {', '.join(bad)}")
                kw[s] = part(**sub)
            if kw.get("out") is not None:
                kw["out"] = Path(kw["out"])
            return cls(**kw).validate()  # data: __post_init__ (one folder or null in configs written before)
        except TypeError as e:
            raise ShapeHandlesError(f"{where}: bad config ({e})") from None

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1, sort_keys=True) + "\n"


def data_folders(data: str | os.PathLike | Iterable[str | os.PathLike] | None) -> tuple[Path, ...]:
    """``--data`` as a tuple of folders: a single path (the form before several folders) is a 1-tuple,
    None none, so ``TrainConfig(data=path)`` and old configs' ``"data": "path"`` / ``null`` still read."""
    if data is None:
        return ()
    if isinstance(data, (str, os.PathLike)):
        return (Path(data),)
    return tuple(Path(d) for d in data)


_PARTS: dict[str, type] = {"model": ModelConfig, "loss": LossConfig, "optim": OptimConfig}
_SECTION_OF = {f.name: s for s, part in _PARTS.items() for f in dataclasses.fields(part)}


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    """A flat (pre-section) config's fields sorted into the sections; unknown names stay on top."""
    flat = dict(flat)
    flat.setdefault("precision", "fp32")  # configs written before mixed precision trained in fp32
    if flat.get("kind") == "vae":  # ... and VAEs before the prior and the unbiased regulariser
        flat = {**legacy_fields(flat), "vae_regulariser": "batch", **flat}
    if "fused_loss" in flat and "backend" not in flat:
        flat["backend"] = "fused" if flat.pop("fused_loss") else DEFAULT_BACKEND
    out: dict[str, Any] = {s: {} for s in SECTIONS}
    for k, v in flat.items():
        if k in _SECTION_OF:
            out[_SECTION_OF[k]][k] = v
        else:
            out[k] = v
    return out


# Fields (flag names) that may change between a run and its resume without changing the results' meaning.
RESUMABLE_FIELDS = ("data", "out", "device", "precision", "log_every", "checkpoint_every")


def _preset(name: str, **flat: Any) -> TrainConfig:
    return TrainConfig(preset=name).replace(**flat)


PRESETS: dict[str, TrainConfig] = {
    "cuboid-parse": _preset("cuboid-parse", kind="parser", handle_type="cuboid", num_handles=30, latent_dim=1024),
    "spheremesh-parse": _preset(
        "spheremesh-parse", kind="parser", handle_type="sphere_triangle", num_handles=50, latent_dim=1024
    ),
    "cuboid-ae": _preset("cuboid-ae", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512),
    "cuboid-vae": _preset("cuboid-vae", kind="vae", handle_type="cuboid", num_handles=30, latent_dim=256),
    "spheremesh-vae": _preset(
        "spheremesh-vae", kind="vae", handle_type="sphere_triangle", num_handles=50, latent_dim=256
    ),
    "ablation-joint": _preset(
        "ablation-joint", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512, schedule="joint"
    ),
    "ablation-l2": _preset(
        "ablation-l2", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512, similarity="l2"
    ),
    # Baselines (#16): Tulsiani et al. 2017 / Paschalidou et al. 2019 in this framework, 20 primitives as
    # theirs, trained jointly (docs/training.md, "Unsupervised parsers").
    "unsupervised-cuboid": _preset(
        "unsupervised-cuboid", kind="parser", handle_type="cuboid", num_handles=20, latent_dim=1024,
        objective="unsupervised", schedule="joint",
    ),
    "unsupervised-superquadric": _preset(
        "unsupervised-superquadric", kind="parser", handle_type="superquadric", num_handles=20, latent_dim=1024,
        objective="unsupervised", schedule="joint",
    ),
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A copy of preset ``name`` with ``overrides`` (flat flag names) applied, validated."""
    if name not in PRESETS:
        raise ShapeHandlesError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[name].replace(**overrides).validate()
