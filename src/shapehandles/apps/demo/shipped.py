"""The demo's step 4: the shipped parsers (:mod:`shapehandles.pretrained`) on held-out meshes.

Each shipped model's category gets a few meshes of the data its model card names from their *test*
split (seed 0), so no result is a shape the model trained on: its ``held_out`` field (where
``prepare folder`` data lie under the data root) or else the ``prepare SOURCE`` of its command.
Where that data is not found, the demo's own held-out shapes of the category stand in, labelled as
such (procedural, not real); a card naming no source, or only a folder it cannot locate, skips its
category.
Every mesh is parsed by every model of its category as ``shapehandles parse --category C
--handles H --up U --refine`` parses it, and both files are scored against the mesh by the
evaluator (IoU on the protocol's 100k points; Chamfer / F-score on the demo's 10k samples).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from itertools import zip_longest
from pathlib import Path
from typing import Any

import numpy as np

from shapehandles import atomic
from shapehandles.apps.demo.config import Schedule
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, save_handles

NUM_SAMPLES = 10_000  # parse's --num-samples default
SPLIT_SEED = 0  # the shipped models' cards: the seeded split of prepare, seed 0
HELD_OUT_KEYS = {"source", "root", "category", "category_map", "up"}


@dataclass(frozen=True)
class Target:
    """One held-out mesh to parse: where it is, its category, up axis, and whether it is real."""

    path: Path
    category: str
    up: str
    real: bool


def card_source(card: dict[str, Any]) -> tuple[str | None, str]:
    """The source a model card's command prepared (None: not named) and that command's ``--up`` (prepare's default y)."""
    command = str(card.get("command", ""))
    source = re.search(r"\bprepare\s+(\w+)", command)
    up = re.search(r"--up[=\s]+(\S+)", command)
    return (source.group(1) if source else None), (up.group(1) if up else "y")


def card_held_out(card: dict[str, Any]) -> list[dict[str, str]] | None:
    """The card's ``held_out`` field: a list of ``{"source", "up"}`` with, for ``folder``, ``"root"``
    (a folder under the data root) and ``"category"`` or ``"category_map"`` as ``prepare folder`` took
    them; None when the card has none (its command's source is used). One clear line for a bad one."""
    entries = card.get("held_out")
    if entries is None:
        return None
    ok = isinstance(entries, list) and entries and all(
        isinstance(e, dict) and isinstance(e.get("source"), str) and set(e) <= HELD_OUT_KEYS
        and (e["source"] != "folder" or isinstance(e.get("root"), str)) for e in entries)
    if not ok:
        raise ShapeHandlesError(f"model card {card.get('name')!r}: held_out must be a list of objects with a source "
                                f"(and a root for a folder), keys among {', '.join(sorted(HELD_OUT_KEYS))}")
    return entries


def held_out_meshes(entry: dict[str, str], category: str, n: int) -> list[Path]:
    """The first ``n`` mesh files of ``category`` in the test split of one source (a :func:`card_held_out`
    entry; ``root`` under the data root), or one clear line."""
    from shapehandles.data.meshes import MESH_SUFFIXES
    from shapehandles.data.paths import data_root
    from shapehandles.data.prepare import list_source, shape_split

    root = data_root() / entry["root"] if "root" in entry else None
    naming = {k: entry[k] for k in ("category", "category_map") if k in entry}
    _, items = list_source(entry["source"], root=root, categories=(category,), **naming)
    paths = [Path(it.path) for it in items if shape_split(it, SPLIT_SEED)[0] == "test"
             and Path(it.path).suffix.lower() in MESH_SUFFIXES]
    if not paths:
        raise ShapeHandlesError(f"no held-out {category} meshes in {entry.get('root', entry['source'])}")
    return paths[:n]


def _real_targets(entries: list[dict[str, str]], category: str, n: int) -> list[Target]:
    """Up to ``n`` held-out meshes from the entries in order, each turned by its entry's ``--up``; an
    entry whose data are absent is passed over, and when none has any, the first one's line is raised."""
    out: list[Target] = []
    missing: list[ShapeHandlesError] = []
    for entry in entries:
        try:
            out += [Target(p, category, entry.get("up", "y"), True) for p in held_out_meshes(entry, category, n - len(out))]
        except ShapeHandlesError as e:
            missing.append(e)
        if len(out) >= n:
            break
    if not out and missing:
        raise missing[0]
    return out


def choose_targets(models: list, demo_meshes: dict[str, list[Path]], demo_real: bool,
                   sched: Schedule) -> tuple[list[Target], dict[str, dict[str, Any]]]:
    """The meshes per shipped category (round robin up to the schedule's total) and, per category,
    ``meshes`` ("real", "procedural" or None: skipped) and ``what`` it got, in words."""
    from shapehandles.data.paths import data_root

    per_cat: dict[str, list[Target]] = {}
    notes: dict[str, dict[str, Any]] = {}
    for cat in dict.fromkeys(m.card["category"] for m in models):
        card = next(m.card for m in models if m.card["category"] == cat)
        entries = card_held_out(card)
        if entries is None:
            source, up = card_source(card)
            if source is None:
                notes[cat] = {"meshes": None, "what": "skipped: its model card names no prepared source"}
                continue
            if source == "folder":  # a folder of meshes has no default place: the card does not say where it was
                notes[cat] = {"meshes": None, "what": "skipped: its model card's data were prepared from a folder of"
                                                      " meshes (prepare folder) and it has no held_out field to find them"}
                continue
            entries = [{"source": source, "up": up}]
        try:
            per_cat[cat] = _real_targets(entries, cat, sched.shipped_per_category)
            where = ", ".join(f"{e.get('root', e['source'])} (--up {e.get('up', 'y')})" for e in entries)
            notes[cat] = {"meshes": "real", "what": f"real meshes of the test split (seed {SPLIT_SEED}) of {where}"}
        except ShapeHandlesError as e:
            per_cat[cat] = [Target(p, cat, "y", demo_real) for p in demo_meshes.get(cat, [])[: sched.shipped_per_category]]
            kind = "real" if demo_real else "procedural"
            notes[cat] = {"meshes": kind if per_cat[cat] else None, "data_missing": True, "what": (
                f"the demo's held-out {kind} shapes, not the model's real data: those were not found at {data_root()} ({e})"
                if per_cat[cat] else f"skipped: {e}, and the demo holds out no {cat}")}
    chosen = [t for rank in zip_longest(*per_cat.values()) for t in rank if t is not None]
    return chosen[: sched.shipped_meshes], notes


def step_summary(targets: list[Target], notes: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What the step parsed: ``meshes`` ("real", "procedural", both or "no"), ``data_root`` where some real data
    were not found (else None), and the notes per category."""
    from shapehandles.data.paths import data_root

    meshes = " and ".join("real" if k else "procedural" for k in sorted({t.real for t in targets}, reverse=True)) or "no"
    missing = any(n.get("data_missing") for n in notes.values())
    return {"meshes": meshes, "data_root": str(data_root()) if missing else None, "categories": notes}


def parse_like_cli(model: Any, path: Path, up: str) -> tuple[HandleSet, HandleSet, dict[str, Any]]:
    """``parse PATH --up UP`` and ``parse PATH --up UP --refine`` (seed 0, default steps): both sets and the timings."""
    from shapehandles.apps.parse import parse_surface
    from shapehandles.apps.refine import RefineSettings
    from shapehandles.data.points import read_points

    t0 = time.perf_counter()
    points = read_points(path, num_samples=NUM_SAMPLES, seed=0)
    t_read = time.perf_counter() - t0
    settings = RefineSettings(seed=0)
    parsed = parse_surface(model, points, up, seed=0, refine=settings)
    for hs in (parsed.handles, parsed.refined):
        hs.meta["source"] = str(path)
    seconds = {"parse": t_read + parsed.seconds["parse"], "refine": parsed.seconds["refine"]}
    return parsed.handles, parsed.refined, {**seconds, "refine_steps": settings.steps}


def parse_with_shipped(targets: list[Target], models: list, out: Path) -> list[dict[str, Any]]:
    """Parse and refine every target with each shipped model of its category into ``out/<model>/``; one row each."""
    from shapehandles.apps.demo.evaluation import DEMO_SURFACE_SAMPLES
    from shapehandles.data.meshes import load_mesh
    from shapehandles.eval.evaluator import evaluate_pair
    from shapehandles.eval.protocol import Protocol
    from shapehandles.eval.shapes import Shape
    from shapehandles.inference import load_checkpoint

    protocol = Protocol(n_surface=DEMO_SURFACE_SAMPLES)
    gts = {t.path: Shape(t.path, mesh=load_mesh(t.path, t.up)) for t in targets}  # each scored by every model
    rows = []
    for m in models:
        model = load_checkpoint(m.weights, device="cpu")
        folder = atomic.ensure_writable_dir(out / m.name)
        for t in (t for t in targets if t.category == m.card["category"]):
            parsed, refined, seconds = parse_like_cli(model, t.path, t.up)
            gt = gts[t.path]
            row: dict[str, Any] = {"model": m.name, "category": t.category, "mesh": str(t.path), "up": t.up,
                                   "real": t.real, "refine_steps": seconds.pop("refine_steps"),
                                   "seconds": {k: round(v, 2) for k, v in seconds.items()}}
            for name, hs, suffix in (("parse", parsed, ".json"), ("refined", refined, ".refined.json")):
                hs.meta["model"] = m.name
                file = save_handles(hs, folder / f"{t.path.stem}{suffix}")
                score = evaluate_pair(hs, gt, protocol)
                row[name] = {"file": str(file), **{k: score[k] for k in ("iou", "chamfer_l1", "fscore", "handles")}}
            rows.append(row)
    return rows


def model_means(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per model: how many meshes, mean parse / refined IoU, the refinement's steps, mean seconds."""
    means = {}
    for name in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == name]
        means[name] = {"n": len(mine), "parse_iou": float(np.mean([r["parse"]["iou"] for r in mine])),
                       "refined_iou": float(np.mean([r["refined"]["iou"] for r in mine])),
                       "refine_steps": mine[0]["refine_steps"],
                       "seconds": {k: round(float(np.mean([r["seconds"][k] for r in mine])), 2) for k in ("parse", "refine")}}
    return means
