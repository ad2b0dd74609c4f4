"""Typed training configuration and the presets for the paper's experiments.

Defaults are the paper's (Sec. 3.2, 4): Adam at 1e-3, 5k iterations per alternating stage,
the distance-field similarity on a 4^3 probe grid, 30 cuboids / 50 sphere-triangles,
1024 input points and 1024 / 512 / 256-d codes for the parser / auto-encoder / VAE. The batch
size is not given in the paper; 32 is ours.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from shapehandles.errors import ShapeHandlesError
from shapehandles.handles import get_handle_type, handle_type_names
from shapehandles.model_kinds import KINDS, Kind

Precision = Literal["auto", "bf16", "fp32"]  # see shapehandles.train.precision
Schedule = Literal["alternating", "joint"]
Similarity = Literal["field", "l2"]


@dataclass
class TrainConfig:
    """One training run. ``preset`` names where the defaults came from."""

    preset: tyro.conf.Suppress[str] = "custom"
    kind: Kind = "parser"
    """parser: points -> handles; autoencoder / vae: handles -> handles."""
    handle_type: str = "cuboid"
    num_handles: int = 30
    """N, the largest set the decoder generates (paper: 30 cuboids, 50 sphere-meshes)."""
    latent_dim: int = 1024
    hidden: int = 256
    num_points: int = 1024
    """Points per input shape (parser); each shape's points are resampled to this many."""

    data: Path | None = None
    """Prepared dataset folder (``shapehandles prepare``)."""
    split: str = "train"
    out: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None
    """Run folder: config, checkpoint, metrics and loss curve go here."""

    schedule: Schedule = "alternating"
    """alternating: stage 1 trains g_p on coverage, stage 2 g_e on P + C; joint: both on P + C."""
    similarity: Similarity = "field"
    """field: the paper's distance-field similarity; l2: L2 on parameters (ablation)."""
    iterations: int = 5000
    """Per stage; a joint run trains 2x this many iterations so both see the same updates."""
    batch_size: int = 32
    """Shapes per process and iteration (the global batch is this times the world size)."""
    lr: float = 1e-3
    probes_per_axis: int = 4
    """The similarity's probe grid is this many points per axis over [-1, 1]^3 (paper: 4)."""
    fused_loss: bool = False
    """CPU only: compute the set losses with the fused kernels (exact D, ~3x faster per loss
    step). Off by default: it trains measurably differently from the tensor path (docs/training.md)."""
    vae_lambda: float = 0.1
    vae_c: float = 0.01
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 10
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Precision = "auto"
    """Networks under bf16 autocast. auto: the parser's, where the CPU has AMX / AVX-512-BF16 or the
    GPU bf16; fp32 switches it off. Set losses and optimiser are always fp32 (docs/training.md)."""

    def validate(self) -> "TrainConfig":
        """Raise one clear line for a value that cannot work."""
        if self.kind not in KINDS:
            raise ShapeHandlesError(f"unknown model kind {self.kind!r}; use one of {', '.join(KINDS)}")
        if self.handle_type not in handle_type_names():
            raise ShapeHandlesError(f"unknown handle type {self.handle_type!r}; known: {', '.join(handle_type_names())}")
        positive = ("num_handles", "latent_dim", "hidden", "num_points", "iterations", "probes_per_axis")
        for name in positive + ("checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise ShapeHandlesError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise ShapeHandlesError(f"--batch-size must be at least 2 (batch norm needs two shapes), got {self.batch_size}")
        if not self.lr > 0:
            raise ShapeHandlesError(f"--lr must be positive, got {self.lr}")
        if self.vae_c < 0 or self.vae_lambda < 0:
            raise ShapeHandlesError("--vae-c and --vae-lambda must be non-negative")
        return self

    @property
    def num_params(self) -> int:
        return get_handle_type(self.handle_type).num_params

    def stages(self) -> list[str]:
        """Stage names in order: ``params`` then ``existence``, or one ``joint`` stage."""
        return ["params", "existence"] if self.schedule == "alternating" else ["joint"]

    def stage_iterations(self) -> int:
        return self.iterations if self.schedule == "alternating" else 2 * self.iterations

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        for k in ("data", "out"):
            out[k] = None if out[k] is None else str(out[k])
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any], where: str = "config") -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(obj) - names)
        if unknown:
            raise ShapeHandlesError(f"{where}: unknown config field(s) {', '.join(unknown)}")
        kw = dict(obj)
        kw.setdefault("precision", "fp32")  # configs written before mixed precision trained in fp32
        for k in ("data", "out"):
            if kw.get(k) is not None:
                kw[k] = Path(kw[k])
        try:
            return cls(**kw).validate()
        except TypeError as e:
            raise ShapeHandlesError(f"{where}: bad config ({e})") from None

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1, sort_keys=True) + "\n"


# Fields that may change between a run and its resume without changing the results' meaning.
RESUMABLE_FIELDS = ("data", "out", "device", "precision", "log_every", "checkpoint_every")


def _preset(name: str, **kw: Any) -> TrainConfig:
    return TrainConfig(preset=name, **kw)


PRESETS: dict[str, TrainConfig] = {
    "cuboid-parse": _preset("cuboid-parse", kind="parser", handle_type="cuboid", num_handles=30, latent_dim=1024),
    "spheremesh-parse": _preset(
        "spheremesh-parse", kind="parser", handle_type="sphere_triangle", num_handles=50, latent_dim=1024
    ),
    "cuboid-ae": _preset("cuboid-ae", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512),
    "cuboid-vae": _preset("cuboid-vae", kind="vae", handle_type="cuboid", num_handles=30, latent_dim=256),
    "ablation-joint": _preset(
        "ablation-joint", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512, schedule="joint"
    ),
    "ablation-l2": _preset(
        "ablation-l2", kind="autoencoder", handle_type="cuboid", num_handles=30, latent_dim=512, similarity="l2"
    ),
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A copy of preset ``name`` with ``overrides`` applied, validated."""
    if name not in PRESETS:
        raise ShapeHandlesError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides).validate()
