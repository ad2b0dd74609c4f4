"""Train the shipped front estimator (:mod:`shapehandles.orient.front`) and write its weights.

Data: the shapes whose front is known, all turned +Y up and front +Z: the training split
(:func:`shapehandles.orient.dataset.split`, the up estimator's, so the same meshes stay held out)
of COSEG chairs with a back (they face +X: turned a quarter; the 49 stools, no label 1, have no
front) and TOSCA (cat, horse, wolf; the dog is held out),
plus seeded procedural chairs, airplanes (jets, and propeller planes, biplanes and gliders:
``procedural.light_airplane``) and animals and posed animals (tables have no front).
Each pool weighs the same in a batch. Every sample is 2048 of a shape's 4096 canonical points,
scaled per axis by 0.85-1.15, mirrored across x with probability 1/2, tilted by up to 8 degrees
(an up axis is never exact), turned about +Y by one of the four quarter turns (its label: where +Z
went), renormalised and jittered by 0.005. Each member is one MLP
(:class:`shapehandles.orient.model.UpNet` on :data:`shapehandles.orient.front.SIZE` features).

    .venv/bin/python benchmarks/train_front.py [--steps 2500] [--seeds 0 1 2] [--out src/shapehandles/orient/front_weights.safetensors]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from shapehandles.data.meshes import sample_surface
from shapehandles.data.paths import data_root
from shapehandles.data.procedural import generate, light_airplane, posed_animal
from shapehandles.data.sources.coseg import read_eseg
from shapehandles.orient.dataset import LabelledMesh, canonical_points, labelled_meshes, split
from shapehandles.orient.estimator import normalise_points
from shapehandles.orient.front import FORMAT, SIZE, WEIGHTS, front_profiles, yaw

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_orient import POOL_POINTS, WIDTHS, draw, save, tilt, train_member, turned  # noqa: E402

SEEDS = (0, 1, 2)
FRONT_OF = {"coseg_chairs": 1, "tosca": 0}  # the quarter turn whose yaw(k) @ +Z is the folder's front
PROCEDURAL = ("chair", "airplane", "animal")


def has_front(mesh: LabelledMesh) -> bool:
    """Whether a real mesh's front is known: a TOSCA animal, or a COSEG chair with a back (label 1;
    its stools have none)."""
    if mesh.folder == "tosca":
        return True
    return mesh.folder == "coseg_chairs" and 1 in read_eseg(mesh.path.parent.parent / "seg" / f"{mesh.path.stem}.eseg")


def pools(cache: Path, procedural: int) -> list[np.ndarray]:
    """One ``(shapes, 4096, 3)`` array of upright, front +Z canonical points per pool."""
    train, _ = split(labelled_meshes(data_root()))
    out = []
    for folder, k in FRONT_OF.items():
        out.append(np.stack([canonical_points(m, POOL_POINTS, cache) @ yaw(k) for m in train
                             if m.folder == folder and has_front(m)]))
    kinds = [[generate(c, 10_000 + s) for s in range(procedural)] for c in PROCEDURAL]
    extra = [[posed_animal(20_000 + s) for s in range(procedural)], [light_airplane(10_000 + s) for s in range(procedural)]]
    for shapes in kinds + extra:
        out.append(np.stack([normalise_points(sample_surface(s.vertices, s.faces, POOL_POINTS, seed=i))
                             for i, s in enumerate(shapes)]))
    return [p.astype(np.float32) for p in out]


def batch(data: list[np.ndarray], rng: np.random.Generator, size: int, points: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The side views ``(size, 4, SIZE)`` of augmented shapes and their front classes."""
    xs, ys = [], []
    for _ in range(size):
        p = draw(data, rng, points)
        k = int(rng.integers(4))
        xs.append(front_profiles(turned(p, yaw(k) @ tilt(rng, 8.0), rng)))
        ys.append(k)
    return torch.from_numpy(np.stack(xs)), torch.tensor(ys)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--procedural", type=int, default=60, help="procedural shapes per pool")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/orient_points"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="one ensemble member per seed")
    ap.add_argument("--out", type=Path, default=WEIGHTS)
    args = ap.parse_args()
    t0 = time.time()
    data = pools(args.cache, args.procedural)
    print(f"{sum(len(p) for p in data)} training shapes in {len(data)} pools ({time.time() - t0:.0f} s)", flush=True)
    members = [train_member(data, seed, args, batch, SIZE) for seed in args.seeds]
    config = {"widths": list(WIDTHS), "points": args.points, "steps": args.steps, "batch": args.batch,
              "procedural": args.procedural, "seeds": list(args.seeds)}
    save(members, config, args.out, FORMAT)
    print(f"{time.time() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
