"""Ship a trained parser: its checkpoint stripped to inference weights, and a model card skeleton.

The weights file keeps the ``model/*`` tensors (stored as ``dtype``) and the training config, so
:func:`shapehandles.inference.load_checkpoint` reads it as any checkpoint; the optimizer and RNG
state are dropped. The card's fields come from the checkpoint (handle type, N, point count, data,
split, schedule, the ``train`` command that reproduces the run); the measured numbers and the
data's licence are left for the person who ships it to fill in (``null`` / ``FILL IN``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import torch

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.models import checkpoint as ckpt_file
from shapehandles.pretrained import CARD, FRONTS, HANDLES, WEIGHTS, ShippedModel, card_text, models_dir, read_card, shipped
from shapehandles.train.config import PRESETS, TrainConfig

DTYPES = {"fp16": torch.float16, "fp32": torch.float32}
FILL = "FILL IN"
_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")


def ship(source: Path, name: str, category: str, notes: str = "", dtype: str = "fp16", root: Path | None = None,
         overwrite: bool = False, front: str = "z") -> ShippedModel:
    """Write ``<root>/<name>/`` (weights + card) from the checkpoint (or run folder) ``source``;
    ``front`` is the way its upright training shapes faced (``parse --front auto`` turns inputs so)."""
    if not _NAME.fullmatch(name):
        raise ShapeHandlesError(f"model name {name!r}: use lower-case letters, digits, '-' and '_'")
    if not _NAME.fullmatch(category):
        raise ShapeHandlesError(f"category {category!r}: use one lower-case word such as chair")
    if front not in FRONTS:
        raise ShapeHandlesError(f"unknown front {front!r}; use one of {', '.join(FRONTS)}")
    if dtype not in DTYPES:
        raise ShapeHandlesError(f"unknown dtype {dtype!r}; use one of {', '.join(DTYPES)}")
    ck = ckpt_file.read(source)
    model = ck.model_config()
    if model.kind != "parser":
        raise ShapeHandlesError(f"{ck.path}: only parsers ship; this checkpoint is a {model.kind}")
    handles = {t: h for h, t in HANDLES.items()}.get(model.handle_type)
    if handles is None:
        raise ShapeHandlesError(f"{ck.path}: {model.handle_type} parsers cannot ship (parse --handles knows {', '.join(HANDLES)})")
    state = json.loads(ck.meta.get("state", "{}"))
    if not state.get("complete"):
        raise ShapeHandlesError(f"{ck.path}: the run has not finished (step {state.get('step')}); ship a finished run")
    root = models_dir() if root is None else Path(root)
    dest = root / name
    if dest.exists() and not overwrite:
        raise ShapeHandlesError(f"{dest} already holds a shipped model: pass --overwrite to replace it")
    twin = [m.name for m in shipped(root) if (m.card["category"], m.card["handles"]) == (category, handles) and m.name != name]
    if twin:  # parse --category / --handles must name one model
        raise ShapeHandlesError(f"{category} / {handles} already ships as {twin[0]}: replace that one (--name {twin[0]} --overwrite)")
    config = TrainConfig.from_json(ck.config, where=str(ck.path))
    tensors = {k: (v.to(DTYPES[dtype]) if v.is_floating_point() else v).contiguous()
               for k, v in ck.tensors.items() if k.startswith("model/")}
    fields = {
        "name": name, "category": category, "handles": handles, "handle_type": model.handle_type,
        "num_handles": model.num_handles, "num_points": model.num_points, "latent_dim": model.latent_dim,
        "dtype": dtype, "front": front, "data": " ".join(map(str, config.data)), "split": config.split, "schedule": schedule(config),
        "steps_trained": state.get("step"), "command": command(config), "licence": FILL,
        "iou": None, "chamfer_l1": None, "fscore": None, "measured_on": FILL,
    }
    from safetensors.torch import save

    with atomic.atomic_folder(dest) as stage:  # plain writes: the files get the umask's permissions
        (stage / WEIGHTS).write_bytes(save(tensors, metadata={"format": ckpt_file.FORMAT, "config": json.dumps(ck.config)}))
        (stage / CARD).write_text(card_text(fields, _body(fields, notes)), encoding="utf-8")
    return ShippedModel(dest, read_card(dest / CARD))


def schedule(config: TrainConfig) -> str:
    """The run's schedule in words, e.g. ``alternating, 2 x 5000 iterations, batch 32, Adam lr 0.001``."""
    o = config.optim
    return f"{o.schedule}, {len(config.stages())} x {config.stage_iterations()} iterations, batch {o.batch_size}, Adam lr {o.lr}"


def command(config: TrainConfig) -> str:
    """The ``shapehandles train`` command line that reproduces ``config`` (flags where it differs from its preset)."""
    base = PRESETS[config.preset].flat() if config.preset in PRESETS else {}
    words = ["shapehandles", "train", config.preset if config.preset in PRESETS else "custom"]
    for key, value in config.flat().items():
        if key in ("preset", "out") or base.get(key, object()) == value or value is None:
            continue
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            words.append(flag if value else f"--no-{key.replace('_', '-')}")
        elif isinstance(value, list):  # --data A B
            words += [flag, *map(str, value)]
        else:
            words += [flag, str(value)]
    return " ".join(words + ["-o", "RUN"])


def _body(f: dict, notes: str) -> str:
    text = f"""# Model card: `{f['name']}`

**What it does.** Parses a {f['category']} (its surface points, +Y up: pass `--up` for other
inputs) into at most {f['num_handles']} {f['handle_type']} handles:
`shapehandles parse MESH --category {f['category']} --handles {f['handles']} -o OUT.json`.
A PointNet encoder ({f['num_points']} points) and the two-branch decoder (a {f['latent_dim']}-d code),
weights stored as {f['dtype']} (inference only: no optimizer state).

**Data.** `{f['data']}`, split `{f['split']}`. Licence: {f['licence']}.

**Training.** {f['schedule']} ({f['steps_trained']} steps):

    {f['command']}

**Measured.** IoU {f['iou']}, Chamfer-L1 {f['chamfer_l1']}, F-score {f['fscore']} on {f['measured_on']}.
"""
    return text + ("\n" + notes.strip() + "\n" if notes.strip() else "")
