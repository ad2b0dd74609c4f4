"""The torch ``Dataset`` over a prepared folder (see :mod:`shapehandles.data.prepare`).

An item is ``dict(points (N, 3) float32, params (M, D) float32, id, category)``: the shape's
point cloud and its existing handles, both in the canonical frame. :func:`collate_handles`
pads the handle sets of a batch to the largest one and gives their mask.

Splits come from each record's ``meta.split`` (official where the source has one, else the
seeded 80/10/10 of ``prepare``). Augmentation: the paper describes none, so the default is
none. ``augment=True`` rotates each item (points and handles together, the handles by their
type's ``transform``) by a uniform random angle about the up axis +Y - an option of ours, not
the paper's. :func:`augmentation` draws such a map, optionally after the mirror across the x = 0
plane (a reflection: each type's ``transform`` keeps its parameters valid under det -1, since
boxes, superquadrics and balls are symmetric about their own axes); training applies it per batch
slot (:class:`shapehandles.train.data.ShapeStream`), seeded, so a resumed run sees the same batches.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS, load_handles
from shapehandles.handles import get_handle_type

SPLITS = ("train", "val", "test", "all")


MIRROR_X = ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # across the x = 0 plane


def rotation_y(angle: float, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The 3x3 rotation about +Y by ``angle`` radians."""
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=dtype)


def augmentation(rng: np.random.Generator, rotate: bool, mirror: bool) -> torch.Tensor:
    """A random orthogonal 3x3 map (float64): with ``mirror``, the mirror across x = 0 half the time;
    then with ``rotate``, a uniform rotation about +Y. The identity when neither is on."""
    m = torch.eye(3, dtype=torch.float64)
    if mirror and rng.random() < 0.5:
        m = torch.tensor(MIRROR_X, dtype=torch.float64)
    if rotate:
        m = rotation_y(float(rng.uniform(0.0, 2 * math.pi)), torch.float64) @ m
    return m


def apply_map(points: torch.Tensor, params: torch.Tensor, handle_type: str, m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``points (N, 3)`` and handle ``params (M, D)`` under ``x -> m x`` (``m`` orthogonal), the
    handles by their type's ``transform``."""
    transform = get_handle_type(handle_type).transform
    moved = transform(params, m.to(params.dtype), 1.0, torch.zeros(3, dtype=params.dtype))
    return points @ m.to(points.dtype).T, moved


class HandleDataset(Dataset):
    """Shapes of one split of a prepared folder ``root`` (``root/shapes/<id>.json`` + ``.points.npy``),
    or of several: their records in folder order, one handle type, shape ids unique across them."""

    def __init__(
        self, root: str | os.PathLike | Sequence[str | os.PathLike], split: str = "train", augment: bool = False
    ) -> None:
        if split not in SPLITS:
            raise ShapeHandlesError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        one = isinstance(root, (str, os.PathLike))
        self.roots: tuple[Path, ...] = (Path(root),) if one else tuple(Path(r) for r in root)
        if not self.roots:
            raise ShapeHandlesError("no prepared dataset folder given")
        self.split, self.augment = split, augment
        self.records: list[dict[str, Any]] = []
        first: dict[str, Path] = {}  # shape id -> the folder that holds it
        for k, folder in enumerate(self.roots):
            handle_type, records = _read_split(folder, split)
            if k == 0:
                self.handle_type: str = handle_type
            elif handle_type != self.handle_type:
                raise ShapeHandlesError(
                    f"{folder} holds {handle_type} handles but {self.roots[0]} holds {self.handle_type}:"
                    " train on folders of one handle type"
                )
            for rec in records:
                if rec["id"] in first:
                    raise ShapeHandlesError(
                        f"shape id {rec['id']!r} is in both {first[rec['id']]} and {folder}:"
                        " ids must be unique across folders"
                    )
            first.update({rec["id"]: folder for rec in records})
            self.records += records
        if augment:
            check_augmentable(self.handle_type)

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> dict[str, Any]:
        rec = self.records[i]
        try:
            pts = np.load(rec["points_file"], allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ShapeHandlesError(f"cannot read the points of {rec['id']}: {rec['points_file']} ({e})") from None
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ShapeHandlesError(f"{rec['points_file']}: expected (N, 3) points, got {pts.shape}")
        points = torch.as_tensor(np.asarray(pts, dtype=np.float32))
        params = rec["params"]
        if self.augment:
            angle = float(torch.rand(()) * 2 * math.pi)
            points, params = apply_map(points, params, self.handle_type, rotation_y(angle, torch.float64))
        return {"points": points, "params": params.clone(), "id": rec["id"], "category": rec["category"]}


def _read_split(root: Path, split: str) -> tuple[str, list[dict[str, Any]]]:
    """The handle type and the records of ``split`` in one prepared folder (sorted by file name)."""
    shapes = root / "shapes"
    if not shapes.is_dir():
        raise ShapeHandlesError(f"not a prepared dataset (no shapes/ folder): {root}")
    records: list[dict[str, Any]] = []
    types = set()
    for f in sorted(shapes.glob("*.json")):
        if f.name.startswith("."):  # a temporary file of an interrupted write
            continue
        hs = load_handles(f)
        if split != "all" and hs.meta.get("split") != split:
            continue
        keep = hs.existence > EXISTS
        types.add(hs.type)
        records.append({
            "id": str(hs.meta.get("id", f.stem)),
            "category": str(hs.meta.get("category", "")),
            "params": torch.as_tensor(hs.params[keep], dtype=torch.float32),
            "points_file": f.with_name(f.name[: -len(".json")] + ".points.npy"),
        })
    if not records:
        raise ShapeHandlesError(f"{root}: no prepared shapes in split {split!r}")
    if len(types) > 1:
        raise ShapeHandlesError(f"{root}: records mix handle types {sorted(types)}")
    return types.pop(), records


def check_augmentable(handle_type: str) -> None:
    """Raise one clear line when ``handle_type`` cannot be moved by augmentation (no ``transform``)."""
    if get_handle_type(handle_type).transform is None:
        raise ShapeHandlesError(f"augmentation does not know how to rotate {handle_type!r} handles")


def collate_handles(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch items: ``points (B, N, 3)``, ``params (B, Mmax, D)`` zero-padded, ``mask (B, Mmax)`` bool."""
    if not items:
        raise ShapeHandlesError("cannot collate an empty batch")
    n = {tuple(it["points"].shape) for it in items}
    if len(n) > 1:
        raise ShapeHandlesError(f"items have different point counts {sorted(n)}: prepare them with one --points")
    B = len(items)
    D = items[0]["params"].shape[-1]
    mmax = max(int(it["params"].shape[0]) for it in items)
    params = torch.zeros(B, mmax, D, dtype=torch.float32)
    mask = torch.zeros(B, mmax, dtype=torch.bool)
    for b, it in enumerate(items):
        m = it["params"].shape[0]
        params[b, :m] = it["params"]
        mask[b, :m] = True
    return {
        "points": torch.stack([it["points"] for it in items]),
        "params": params,
        "mask": mask,
        "ids": [it["id"] for it in items],
        "categories": [it["category"] for it in items],
    }
