"""Deterministic batches: which shapes, and which of their points, each process sees at each step.

The order is a pure function of ``(seed, epoch)`` and the point subsets of ``(seed, step,
slot)``, so a resumed run sees exactly the batches of an uninterrupted one without saving any
sampler state. Under DDP each epoch's permutation is padded to a multiple of the world size and
dealt out ``rank::world`` (what ``torch.utils.data.DistributedSampler`` does), so the ranks see
disjoint shards. Batches run across epoch boundaries: batch ``t`` holds elements
``t*B .. t*B+B-1`` of the rank's endless stream, so even a dataset smaller than a batch works.
Augmentation (``rotate`` about +Y, ``mirror`` across x = 0; off by default) is drawn per ``(seed,
step, rank, slot)`` too (:func:`shapehandles.data.handle_dataset.augmentation`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Protocol

import numpy as np
import torch

from shapehandles.errors import ShapeHandlesError
from shapehandles.handles import HandleType
from shapehandles.train.config import data_folders


class ShapeDataset(Protocol):
    """What training needs: ``HandleDataset`` (:mod:`shapehandles.data.handle_dataset`) provides it."""

    handle_type: str | HandleType

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> dict[str, Any]: ...


def open_dataset(roots, split: str, handle_type: str | None) -> ShapeDataset:
    """The prepared dataset at ``roots`` (one folder or several: their union), checked to hold shapes
    and ``handle_type`` handles (None: any)."""
    from shapehandles.data.handle_dataset import HandleDataset

    folders = data_folders(roots)
    if not folders:
        raise ShapeHandlesError("no dataset given: pass --data DIR (a folder made by 'shapehandles prepare')")
    ds = HandleDataset(folders, split)
    named = " ".join(map(str, folders))
    if handle_type is not None and type_name(ds) != handle_type:
        raise ShapeHandlesError(
            f"dataset {named} holds {type_name(ds)} handles but the config trains {handle_type} (--handle-type)"
        )
    if len(ds) == 0:
        raise ShapeHandlesError(f"dataset {named} has no shapes in split {split!r}")
    return ds


def type_name(dataset: ShapeDataset) -> str:
    t = dataset.handle_type
    return t if isinstance(t, str) else t.name


def seed_of(*key: int) -> int:
    """A 32-bit seed mixed from integer keys (``SeedSequence``), for per-step generators."""
    return int(np.random.SeedSequence([k & 0xFFFFFFFF for k in key]).generate_state(1)[0])


class ShapeStream:
    """Batches for one process: ``batch(step)`` is a pure function of ``(seed, step, rank, world)``."""

    def __init__(
        self, dataset: ShapeDataset, batch_size: int, seed: int, num_points: int, rank: int = 0, world: int = 1,
        rotate: bool = False, mirror: bool = False,
    ):
        self.dataset, self.batch_size, self.seed = dataset, batch_size, seed
        self.num_points, self.rank, self.world = num_points, rank, world
        self.rotate, self.mirror = rotate, mirror
        if rotate or mirror:
            from shapehandles.data.handle_dataset import check_augmentable

            check_augmentable(type_name(dataset))
        self.n = len(dataset)
        self.per_rank = -(-self.n // world)  # ceil: every rank gets as many per epoch
        self._items: dict[int, dict[str, Any]] = {}

    @lru_cache(maxsize=4)
    def _shard(self, epoch: int) -> np.ndarray:
        order = np.random.default_rng(seed_of(self.seed, epoch)).permutation(self.n)
        padded = np.resize(order, self.per_rank * self.world)  # repeats the head, like DistributedSampler
        return padded[self.rank :: self.world]

    def indices(self, step: int) -> list[int]:
        """Dataset indices of this rank's batch at ``step``."""
        start = step * self.batch_size
        out = []
        for s in range(start, start + self.batch_size):
            epoch, pos = divmod(s, self.per_rank)
            out.append(int(self._shard(epoch)[pos]))
        return out

    def _item(self, i: int) -> dict[str, Any]:
        if i not in self._items:
            self._items[i] = self.dataset[i]
        return self._items[i]

    def _points(self, pts: np.ndarray, step: int, slot: int, shape_id: str) -> np.ndarray:
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ShapeHandlesError(f"shape {shape_id}: expected points (N, 3), got shape {pts.shape}")
        rng = np.random.default_rng(seed_of(self.seed, step, self.rank, slot, 1))
        replace = len(pts) < self.num_points
        return pts[rng.choice(len(pts), self.num_points, replace=replace)]

    def batch(self, step: int, device: torch.device | str = "cpu") -> dict[str, Any]:
        """``points (B, num_points, 3)``, ``params (B, Mmax, D)`` zero-padded, ``mask (B, Mmax)``, ``ids``."""
        from shapehandles.data.handle_dataset import apply_map, augmentation, collate_handles

        items = []
        for slot, i in enumerate(self.indices(step)):
            item = dict(self._item(i))
            pts = self._points(np.asarray(item["points"], dtype=np.float32), step, slot, item["id"])
            item["points"] = torch.from_numpy(pts)
            item["params"] = torch.as_tensor(item["params"], dtype=torch.float32)
            if self.rotate or self.mirror:
                rng = np.random.default_rng(seed_of(self.seed, step, self.rank, slot, 2))
                m = augmentation(rng, self.rotate, self.mirror)
                item["points"], item["params"] = apply_map(item["points"], item["params"], type_name(self.dataset), m)
            items.append(item)
        b = collate_handles(items)
        for k in ("points", "params", "mask"):
            b[k] = torch.as_tensor(b[k]).to(device)
        return b
