"""Tiny prepared datasets for the training / inference tests (the layout of ``shapehandles prepare``).

``shapes/<id>.json`` is a handle file, ``shapes/<id>.points.npy`` points sampled on its handles'
surfaces. Cuboids are axis-aligned boxes; shapes have different numbers of handles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapehandles.handle_file import HandleSet, save_handles
from shapehandles.handles import get_handle_type

# (centre, half-extents) boxes per shape: a "table", a "stool", a "bar", a "shelf".
SHAPES = [
    [((0, 0.5, 0), (0.6, 0.05, 0.4)), ((-0.5, 0, 0), (0.05, 0.45, 0.05)), ((0.5, 0, 0), (0.05, 0.45, 0.05))],
    [((0, 0.2, 0), (0.3, 0.05, 0.3)), ((0, -0.3, 0), (0.05, 0.45, 0.05))],
    [((0, 0, 0), (0.7, 0.1, 0.1))],
    [((0, 0.6, 0), (0.5, 0.05, 0.3)), ((0, 0, 0), (0.5, 0.05, 0.3)), ((0, -0.6, 0), (0.5, 0.05, 0.3)),
     ((-0.5, 0, 0), (0.05, 0.6, 0.3))],
]


def cuboid_params(boxes) -> np.ndarray:
    return np.array([[*c, *l, 1, 0, 0, 0, 1, 0] for c, l in boxes], dtype=np.float64)


def make_dataset(
    root: Path, shapes=SHAPES, num_points: int = 256, handle_type: str = "cuboid", split: str = "train"
) -> Path:
    """Write the shapes as a prepared folder and return ``root``."""
    ht = get_handle_type(handle_type)
    (root / "shapes").mkdir(parents=True, exist_ok=True)
    for k, boxes in enumerate(shapes):
        params = cuboid_params(boxes) if handle_type == "cuboid" else np.asarray(boxes, dtype=np.float64)
        hs = HandleSet(handle_type, params, meta={"category": "toy", "split": split})
        sid = f"toy{k:02d}"
        save_handles(hs, root / "shapes" / f"{sid}.json")
        per = -(-num_points // len(params))
        pts = np.concatenate([ht.sample_surface(p, per, seed=k * 31 + i) for i, p in enumerate(params)])[:num_points]
        np.save(root / "shapes" / f"{sid}.points.npy", pts.astype(np.float32))
    return root


TINY = dict(num_handles=8, latent_dim=64, hidden=64, num_points=128, batch_size=4, iterations=20,
            checkpoint_every=5, log_every=1)


def train_tiny_vae(data: Path, out: Path, iterations: int = 15) -> Path:
    """A tiny cuboid VAE trained by the real loop on ``data``; returns its checkpoint file."""
    from shapehandles.threads import torch_threads
    from shapehandles.train import checkpoint as ckpt_io
    from shapehandles.train import preset, run

    with torch_threads():
        run(preset("cuboid-vae", data=data, out=out, **{**TINY, "iterations": iterations}), progress=False)
    return out / ckpt_io.FILENAME
