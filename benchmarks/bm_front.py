"""The shipped front estimator on held-out shapes whose front is known, alone and after the up axis.

Held out: the up estimator's split (:func:`shapehandles.orient.dataset.split`, never trained on) of
COSEG chairs with a back (front +X; stools have none), the airplanes whose nose was labelled by
eye (``front_labels.json`` beside this script: 50 of the 52 held out) and TOSCA (the dog's eight
poses, front +Z after ``--up z``), and procedural chairs, airplanes, animals, posed animals and
light airplanes (propeller planes, biplanes, gliders) of seeds 1-20 (training used 10000+ and
20000+). Two measures per shape: the front recovered from the upright points under each of the
four quarter turns about +Y (a fresh 2048-point subset each); and, under each of the 24 axis
rotations, the whole orientation (up by :func:`estimate_up`, then front) recovered. Writes a table.

    .venv/bin/python benchmarks/bm_front.py [--cache /tmp/orient_points] [--out benchmarks/results/front.md]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.data.meshes import sample_surface
from shapehandles.data.paths import data_root
from shapehandles.data.procedural import generate, light_airplane, posed_animal
from shapehandles.eval.report import machine
from shapehandles.orient.dataset import canonical_points, labelled_meshes, split
from shapehandles.orient.estimator import estimate_up
from shapehandles.orient.front import FRONT_NAMES, WEIGHTS, estimate_front, yaw
from shapehandles.orient.rotations import axis_rotations

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_front import FRONT_OF, POOL_POINTS, has_front  # noqa: E402

LABELS = Path(__file__).with_name("front_labels.json")


def held_out(cache: Path) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Per group (a source folder, a procedural kind), ``(name, upright front-+Z points)``."""
    _, test = split(labelled_meshes(data_root()))
    out = defaultdict(list)
    noses = json.loads(LABELS.read_text())["fronts"]
    for m in test:
        if m.folder in FRONT_OF and has_front(m):
            out[m.folder].append((m.key, canonical_points(m, POOL_POINTS, cache).astype(np.float64) @ yaw(FRONT_OF[m.folder])))
        elif m.key in noses:
            turn = yaw(FRONT_NAMES.index(noses[m.key]))
            out["airplanes (nose by eye)"].append((m.key, canonical_points(m, POOL_POINTS, cache).astype(np.float64) @ turn))
    makers = {"procedural chair": lambda s: generate("chair", s), "procedural airplane": lambda s: generate("airplane", s),
              "procedural animal": lambda s: generate("animal", s), "posed animal": posed_animal,
              "procedural propeller plane / biplane / glider": light_airplane}
    for name, make in makers.items():
        for s in range(1, 21):
            shape = make(s)
            out[name].append((f"{name} {s}", sample_surface(shape.vertices, shape.faces, POOL_POINTS, seed=s)))
    return out


def score(points: np.ndarray, weights: Path) -> tuple[float, float]:
    """Shares of the four quarter turns whose front is recovered, and of the 24 rotations whose
    whole orientation (up estimated, then front) is."""
    fronts = [estimate_front(points @ yaw(k).T, seed=k, weights=weights).front == FRONT_NAMES[k] for k in range(4)]
    whole = []
    for k, g in enumerate(axis_rotations()):
        x = points @ g.T
        up = estimate_up(x, seed=k)
        upright = x @ up.rotation.T
        turn = estimate_front(upright, seed=k, weights=weights).turn @ up.rotation  # input -> canonical
        whole.append(np.allclose(turn @ g, np.eye(3)))
    return float(np.mean(fronts)), float(np.mean(whole))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/orient_points"))
    ap.add_argument("--weights", type=Path, default=WEIGHTS)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "front.md")
    args = ap.parse_args()
    load, t0 = os.getloadavg(), time.time()
    groups = held_out(args.cache)
    lines, misses = [], []
    for name, shapes in groups.items():
        scores = np.array([score(p, args.weights) for _, p in shapes])
        lines.append(f"| {name} | {len(shapes)} | {100 * scores[:, 0].mean():.1f}% | {100 * scores[:, 1].mean():.1f}% |")
        misses += [f"- `{key}`: front {100 * f:.0f}%, whole {100 * w:.0f}%" for (key, _), (f, w) in zip(shapes, scores) if f < 1]
        print(lines[-1], flush=True)
    n = sum(len(s) for s in groups.values())
    text = "\n".join([
        "# Front estimator on held-out shapes whose front is known", "",
        f"`.venv/bin/python benchmarks/bm_front.py` (weights: `{args.weights.name}`; {n} shapes in {time.time() - t0:.0f} s"
        f" on {machine()}, load average {' '.join(f'{x:.2f}' for x in load)} at the start). Front: the upright shape under"
        " each of the 4 quarter turns about +Y. Whole: under each of the 24 axis rotations, up estimated, then front;"
        " right when the rotation back to the canonical frame is exact.", "",
        "| | shapes | front recovered (of 4 turns) | whole orientation recovered (of 24 rotations) |",
        "|---|---|---|---|", *lines, "", "## Shapes whose front is not right under every turn", "",
        *(misses or ["none"]), ""])
    atomic.write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
