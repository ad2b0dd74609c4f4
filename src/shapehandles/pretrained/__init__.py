"""The parsers that ship with the package (``shapehandles models``, ``parse --category``).

Each model is a folder here, ``<name>/``, holding ``weights.safetensors`` (a checkpoint stripped to
its ``model/*`` tensors and config, readable by :func:`shapehandles.inference.load_checkpoint`) and
``MODEL_CARD.md``: a front matter of ``key: value`` lines between ``---`` lines (values are JSON
where they parse as JSON, text otherwise) that the code reads and the tests check against the
weights, then Markdown for people. ``scripts/ship_model.py`` writes both. ``SHAPEHANDLES_MODELS``
names another folder of models (tests ship into a temporary one). Torch-free: listing and choosing
a model reads the cards only.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shapehandles.errors import ShapeHandlesError

ENV = "SHAPEHANDLES_MODELS"
WEIGHTS = "weights.safetensors"
CARD = "MODEL_CARD.md"
HANDLES = {"cuboid": "cuboid", "sphere_mesh": "sphere_triangle"}  # --handles -> the handle type
FRONTS = ("z", "x", "-z", "-x")  # a card's optional front (shapehandles.orient.front.FRONT_NAMES)
# what the code reads from a card; the rest (data, split, schedule, command, licence) is for people
REQUIRED = ("name", "category", "handles", "handle_type", "num_handles", "num_points", "latent_dim", "dtype",
            "data", "split", "schedule", "command", "licence", "iou")


def models_dir() -> Path:
    """The folder of shipped models: ``$SHAPEHANDLES_MODELS`` or this package's."""
    return Path(os.environ.get(ENV) or Path(__file__).parent)


@dataclass(frozen=True)
class ShippedModel:
    """One shipped parser: its folder and its card's fields."""

    folder: Path
    card: dict[str, Any]

    @property
    def name(self) -> str:
        return str(self.card["name"])

    @property
    def weights(self) -> Path:
        return self.folder / WEIGHTS

    @property
    def size_bytes(self) -> int:
        return self.weights.stat().st_size

    @property
    def front(self) -> str:
        """The way its training shapes faced once upright (the card's ``front``; +Z by default)."""
        return str(self.card.get("front", "z"))

    def label(self) -> str:
        return f"{self.name} ({self.card['category']}, {self.card['handles']})"


def read_card(path: Path) -> dict[str, Any]:
    """The front-matter fields of a model card, with one clear line for a damaged one."""
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines or lines[0].strip() != "---" or "---" not in (s.strip() for s in lines[1:]):
        raise ShapeHandlesError(f"{path}: a model card starts with its fields between two '---' lines")
    fields: dict[str, Any] = {}
    for line in lines[1 : [s.strip() for s in lines].index("---", 1)]:
        key, sep, value = line.partition(":")
        if not sep:
            raise ShapeHandlesError(f"{path}: model card line {line!r} is not 'key: value'")
        fields[key.strip()] = _value(value.strip())
    missing = [k for k in REQUIRED if k not in fields]
    if missing:
        raise ShapeHandlesError(f"{path}: model card lacks {', '.join(missing)}")
    bad = [k for k in ("num_handles", "num_points", "latent_dim") if not isinstance(fields[k], int)]
    bad += ["iou"] if not (fields["iou"] is None or isinstance(fields["iou"], (int, float))) else []
    if bad:
        raise ShapeHandlesError(f"{path}: model card field(s) {', '.join(bad)} must be numbers (iou: a number or null)")
    if fields.get("front", "z") not in FRONTS:
        raise ShapeHandlesError(f"{path}: model card front {fields['front']!r} is not one of {', '.join(FRONTS)}")
    return fields


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def card_text(fields: dict[str, Any], body: str) -> str:
    """A model card: ``fields`` as its front matter (text stays bare where it reads back as itself), then ``body``."""
    lines = ["---"]
    for key, value in fields.items():
        bare = isinstance(value, str) and _value(value) == value and "\n" not in value
        lines.append(f"{key}: {value if bare else json.dumps(value)}")
    return "\n".join([*lines, "---", "", body.strip(), ""])


def shipped(root: Path | None = None) -> list[ShippedModel]:
    """Every model in ``root`` (default :func:`models_dir`), by name."""
    root = models_dir() if root is None else Path(root)
    if not root.is_dir():
        raise ShapeHandlesError(f"models folder not found: {root} (${ENV})")
    out = []
    for card in sorted(root.glob(f"*/{CARD}")):
        model = ShippedModel(card.parent, read_card(card))
        if not model.weights.is_file():
            raise ShapeHandlesError(f"{card.parent}: shipped model without {WEIGHTS}")
        out.append(model)
    return out


def describe(models: list[ShippedModel]) -> str:
    """What ships, for error messages: ``name (category, handles), ...`` or ``none``."""
    return ", ".join(m.label() for m in models) or "none"


def select(category: str | None, handles: str | None, root: Path | None = None) -> ShippedModel:
    """The one shipped model of ``category`` and ``handles`` (either may be None: any), or one clear line."""
    models = shipped(root)
    fits = [m for m in models if category in (None, m.card["category"]) and handles in (None, m.card["handles"])]
    wanted = " / ".join(x for x in (category, handles) if x) or "any shape"
    if not fits:
        hint = "" if category or handles else "give --checkpoint, or --category and --handles of a shipped model; "
        raise ShapeHandlesError(f"no shipped model for {wanted}; {hint}shipped models: {describe(models)}")
    if len(fits) > 1:
        raise ShapeHandlesError(f"several shipped models fit {wanted}: {describe(fits)}; choose with --category and --handles")
    return fits[0]
