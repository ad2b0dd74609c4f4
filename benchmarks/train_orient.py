"""Train the up-axis estimator shipped in ``src/shapehandles/orient/weights.safetensors``.

Data: the training split (:func:`shapehandles.orient.dataset.split`, seed 0, 30% held out per
source folder) of the labelled real meshes in ``../shared/data`` (COSEG chairs, TOSCA, PSB and
INFOMR with ``orient/labels.json``) plus seeded procedural chairs, tables, airplanes and animals
(Y-up), and animals running, leaping, sprawling or sitting (``procedural.posed_animal``). Each
real source folder, each procedural category and the posed animals weigh the same in a batch. Every
sample is 2048 of a shape's 4096 canonical surface points, scaled per axis by 0.85-1.15, mirrored
across x with probability 1/2, tilted by up to 15 degrees about a random axis, turned by one of
the 24 axis rotations (its label: where +Y went), renormalised and jittered by 0.005; the network
sees its six axis profiles (:mod:`shapehandles.orient.features`). One MLP is trained per seed
(its initial weights and its batches); the shipped estimator averages the five of seeds 0-4, each
over 24 copies of the input tilted by 10 degrees (``estimator.tilt_orbit``).

    .venv/bin/python benchmarks/train_orient.py [--steps 2500] [--seeds 0 1 2 3 4] [--cache /tmp/orient_points]
    .venv/bin/python benchmarks/train_orient.py --seeds 0 --out A.safetensors   # members in parallel, then
    .venv/bin/python benchmarks/train_orient.py --combine A.safetensors B.safetensors ... [--out ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from shapehandles import atomic
from shapehandles.data.meshes import sample_surface
from shapehandles.data.paths import data_root
from shapehandles.data.procedural import CATEGORIES, generate, posed_animal
from shapehandles.orient.dataset import canonical_points, labelled_meshes, split
from shapehandles.orient.estimator import FORMAT, WEIGHTS, load_estimator, normalise_points
from shapehandles.orient.features import SIZE, profiles
from shapehandles.orient.model import UpNet
from shapehandles.orient.rotations import axis_angle, axis_index, axis_rotations

POOL_POINTS = 4096
WIDTHS = (128, 64)
SEEDS = (0, 1, 2, 3, 4)  # the shipped ensemble's members
TILT_ORBIT_DEGREES = 10.0  # at inference, the mean over 24 copies tilted this much (estimator.tilt_orbit)
POSED = 60  # procedural animals running, leaping, sprawling or sitting


def pools(cache: Path, procedural: int, posed: int = 0) -> list[np.ndarray]:
    """One ``(shapes, 4096, 3)`` array of canonical points per source folder / procedural category,
    and one of ``posed`` procedural animals running, leaping, sprawling or sitting (:func:`posed_animal`)."""
    train, _ = split(labelled_meshes(data_root()))
    out = [np.stack([canonical_points(m, POOL_POINTS, cache) for m in train if m.folder == f])
           for f in sorted({m.folder for m in train})]
    kinds = [[generate(c, 10_000 + s) for s in range(procedural)] for c in CATEGORIES]
    for shapes in kinds + ([[posed_animal(20_000 + s) for s in range(posed)]] if posed else []):
        out.append(np.stack([normalise_points(sample_surface(s.vertices, s.faces, POOL_POINTS, seed=s_i))
                             for s_i, s in enumerate(shapes)]).astype(np.float32))
    return out


def tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A rotation by up to ``max_deg`` degrees about a random axis."""
    k = rng.normal(size=3)
    return axis_angle(k, rng.uniform(0, max_deg))


def draw(pools: list[np.ndarray], rng: np.random.Generator, points: int) -> np.ndarray:
    """``points`` of a random shape of a random pool, scaled per axis by 0.85-1.15 and mirrored
    across x half the time (the augmentation before the turn; ``train_front.py`` draws so too)."""
    pool = pools[rng.integers(len(pools))]
    p = pool[rng.integers(len(pool))][rng.choice(POOL_POINTS, points, replace=False)].astype(np.float64)
    return p * rng.uniform(0.85, 1.15, size=3) * np.array([rng.choice((-1.0, 1.0)), 1.0, 1.0])


def turned(p: np.ndarray, turn: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``p`` turned by ``turn``, renormalised and jittered by 0.005."""
    return normalise_points(p @ turn.T) + rng.normal(scale=0.005, size=p.shape)


def batch(pools: list[np.ndarray], rng: np.random.Generator, size: int, points: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The profiles ``(size, 6, SIZE)`` of augmented shapes and their up-axis classes."""
    g = axis_rotations()
    xs, ys = [], []
    for _ in range(size):
        p = draw(pools, rng, points)
        turn = g[rng.integers(len(g))] @ tilt(rng, 15.0)
        p = turned(p, turn, rng)
        xs.append(profiles(p))
        ys.append(axis_index(turn @ np.array([0.0, 1.0, 0.0])))
    return torch.from_numpy(np.stack(xs).astype(np.float32)), torch.tensor(ys)


def train_member(data: list[np.ndarray], seed: int, args: argparse.Namespace, make_batch=None, size: int = SIZE) -> UpNet:
    """One MLP on ``size`` features trained from ``seed`` (its weights and its augmented batches);
    ``make_batch`` (default :func:`batch`) draws the features and labels (``train_front.py`` its own)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = UpNet(WIDTHS, size)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=args.steps)
    t1, correct, seen = time.time(), 0, 0
    for step in range(1, args.steps + 1):
        x, y = (make_batch or batch)(data, rng, args.batch, args.points)
        logits = model(x)
        loss = torch.nn.functional.cross_entropy(logits, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        correct += int((logits.argmax(1) == y).sum())
        seen += len(y)
        if step % 100 == 0:
            print(f"seed {seed} step {step} loss {loss.item():.3f} train acc {correct / seen:.3f} ({time.time() - t1:.0f} s)", flush=True)
            correct = seen = 0
    return model


def save(members: list[UpNet], config: dict, out: Path, fmt: str = FORMAT) -> None:
    """The ensemble as safetensors, its config (and ``fmt``) as JSON metadata."""
    from safetensors.torch import save as to_bytes

    state = {f"members.{i}.{k}": v.detach().contiguous() for i, m in enumerate(members) for k, v in m.state_dict().items()}
    atomic.write_bytes(out, to_bytes(state, metadata={"config": json.dumps({**config, "format": fmt, "members": len(members)})}))
    print(f"wrote {out} ({out.stat().st_size} bytes): {len(members)} members, seeds {config['seeds']}")


def combine(paths: list[Path], out: Path) -> None:
    """One ensemble of the members of several weights files (members trained in parallel processes)."""
    members, seeds, config = [], [], {}
    for p in paths:
        scorer, config = load_estimator(p)
        for m in range(int(config["members"])):
            net, prefix = UpNet(tuple(config["widths"])), f"members.{m}."
            net.load_state_dict({k[len(prefix):]: torch.from_numpy(v) for k, v in scorer.state.items() if k.startswith(prefix)})
            members.append(net)
        seeds += list(config.get("seeds", [config.get("seed")]))
    save(members, {k: v for k, v in config.items() if k not in ("seed", "seeds")}
         | {"seeds": seeds, "tilt_orbit_degrees": TILT_ORBIT_DEGREES}, out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--procedural", type=int, default=60, help="procedural shapes per category")
    ap.add_argument("--posed", type=int, default=POSED, help="posed procedural animals (one pool; 0: none)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/orient_points"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="one ensemble member per seed")
    ap.add_argument("--combine", type=Path, nargs="+", help="instead of training, bundle these weights files' members")
    ap.add_argument("--out", type=Path, default=WEIGHTS)
    args = ap.parse_args()
    if args.combine:
        combine(args.combine, args.out)
        return
    t0 = time.time()
    data = pools(args.cache, args.procedural, args.posed)
    print(f"{sum(len(p) for p in data)} training shapes in {len(data)} pools ({time.time() - t0:.0f} s)", flush=True)
    members = [train_member(data, seed, args) for seed in args.seeds]
    config = {"widths": list(WIDTHS), "points": args.points, "steps": args.steps, "batch": args.batch,
              "procedural": args.procedural, "posed": args.posed, "seeds": list(args.seeds), "tilt_orbit_degrees": TILT_ORBIT_DEGREES}
    save(members, config, args.out)
    print(f"{time.time() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
