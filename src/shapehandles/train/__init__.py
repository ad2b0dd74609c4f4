"""Training: typed configs with the paper's presets, the alternating / joint loop, checkpoints, DDP.

``run(config)`` trains a :class:`TrainConfig` (e.g. ``preset("cuboid-parse", data=..., out=...)``)
and returns the run folder; the CLI is ``shapehandles train PRESET --data DIR -o RUN``.
"""

from typing import TYPE_CHECKING

from shapehandles.train.config import PRESETS, TrainConfig, preset

if TYPE_CHECKING:
    from shapehandles.train.loop import Trainer, build_model, run


def __getattr__(name: str):
    """The loop (and torch) is imported on first use, so configs and ``train --help`` stay light."""
    if name in ("Trainer", "build_model", "run"):
        from shapehandles.train import loop

        return getattr(loop, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["PRESETS", "TrainConfig", "Trainer", "build_model", "preset", "run"]
