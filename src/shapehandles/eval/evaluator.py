"""The stand-alone evaluator: scores handle files against ground truth (meshes or handle files).

It scores files, not models, so any method - ours, a baseline, a user's - goes through the
same code on the same seeded points (docs/protocol.md). :func:`evaluate_pair` scores one
prediction; :func:`pair_inputs` matches prediction and ground-truth files by file stem;
:func:`evaluate` does both and returns per-shape rows (see :mod:`shapehandles.eval.report`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from shapehandles.data.meshes import MESH_SUFFIXES
from shapehandles.errors import ShapeHandlesError
from shapehandles.eval.metrics import iou, surface_scores
from shapehandles.eval.occupancy import PointIndex, handles_occupancy
from shapehandles.eval.protocol import PROTOCOL, Protocol, volume_points, voxel_centres
from shapehandles.eval.shapes import HANDLE_SUFFIX, Shape, in_frame_of, load_shape
from shapehandles.eval.surface import sample_handles_surface
from shapehandles.handle_file import HandleSet, load_handles


@lru_cache(maxsize=2)
def _indices(protocol: Protocol) -> tuple[PointIndex, PointIndex]:
    vol = PointIndex(volume_points(protocol.n_volume, protocol.cube, protocol.volume_seed))
    vox = PointIndex(voxel_centres(protocol.voxel_res))
    return vol, vox


def gt_occupancy(gt: Shape, protocol: Protocol = PROTOCOL):
    """Ground-truth occupancy at the IoU points and the voxel centres; raises if it is empty."""
    vol, vox = _indices(protocol)
    occ = gt.occupancy(vol)
    if not occ.any():
        raise ShapeHandlesError(
            f"{gt.path}: the ground truth occupies none of the {len(vol)} IoU points (an open mesh that encloses "
            "nothing, or a shape outside the canonical frame?)"
        )
    return occ, gt.occupancy(vox)


def evaluate_pair(pred: HandleSet, gt: Shape, protocol: Protocol = PROTOCOL, surface: bool = True) -> dict[str, Any]:
    """The protocol's metrics for one prediction against one ground truth.

    ``surface=False`` skips the surface metrics (Chamfer, F-score): the ``shapehandles iou`` line.
    """
    t0 = time.perf_counter()
    pred = in_frame_of(pred, gt.frame, "prediction")
    vol, vox = _indices(protocol)
    gt_vol, gt_vox = gt_occupancy(gt, protocol)
    row: dict[str, Any] = {
        "iou": iou(handles_occupancy(pred, vol, protocol.exists), gt_vol),
        "voxel_iou": iou(handles_occupancy(pred, vox, protocol.exists), gt_vox),
        "handles": int((pred.existence > protocol.exists).sum()),
    }
    if surface:
        gt_s = gt.surface(protocol.n_surface, protocol.gt_surface_seed)
        pred_s = sample_handles_surface(pred, protocol.n_surface, protocol.pred_surface_seed, protocol.exists)
        row.update(surface_scores(pred_s, gt_s, protocol.fscore_tau))
    if gt.handles is not None:
        row["gt_handles"] = int((gt.handles.existence > protocol.exists).sum())
    row["eval_seconds"] = time.perf_counter() - t0
    seconds = pred.meta.get("seconds")
    if isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and math.isfinite(seconds):
        row["method_seconds"] = float(seconds)
    return row


# --- pairing files ---------------------------------------------------------------------


@dataclass
class Pairing:
    """Matched ``(id, prediction, ground truth)`` files, the ground truths left unmatched, and
    (``evaluate(..., keep_going=True)``) the pairs that could not be scored, with the reason."""

    pairs: list[tuple[str, Path, Path]]
    unmatched_gt: list[str] = field(default_factory=list)
    failed: list[dict[str, str]] = field(default_factory=list)


def _files(root: Path, suffixes: tuple[str, ...], what: str) -> dict[str, Path]:
    if not root.exists():
        raise ShapeHandlesError(f"{what} not found: {root}")
    if root.is_file():
        return {root.stem: root}
    found: dict[str, Path] = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith("."):
            if p.stem in found:
                raise ShapeHandlesError(f"{what} folder {root} has two files for id {p.stem!r}: {found[p.stem]} and {p}")
            found[p.stem] = p
    if not found:
        raise ShapeHandlesError(f"no {what} files ({', '.join(suffixes)}) in {root}")
    return found


def pair_inputs(pred: str | os.PathLike, gt: str | os.PathLike) -> Pairing:
    """Match prediction handle files to ground-truth files by file stem (the shape id).

    A single file on both sides is one pair whatever the names. Every prediction needs a
    ground truth (else one clear error); ground truths without a prediction are listed.
    """
    pred, gt = Path(pred), Path(gt)
    preds = _files(pred, (HANDLE_SUFFIX,), "prediction")
    gts = _files(gt, (HANDLE_SUFFIX, *MESH_SUFFIXES), "ground-truth")
    if pred.is_file() and gt.is_file():
        return Pairing([(pred.stem, pred, gt)])
    missing = [k for k in preds if k not in gts]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise ShapeHandlesError(f"no ground truth for prediction {preds[missing[0]]} (id {missing[0]!r}{more}) in {gt}")
    return Pairing([(k, preds[k], gts[k]) for k in preds], [k for k in gts if k not in preds])


def evaluate(
    pred: str | os.PathLike,
    gt: str | os.PathLike,
    protocol: Protocol = PROTOCOL,
    progress: bool = True,
    keep_going: bool = False,
    up: str = "y",
) -> tuple[list[dict[str, Any]], Pairing]:
    """Score every matched pair; rows carry id, category, file paths and the metrics.

    ``up`` is the ground-truth meshes' up axis (:data:`shapehandles.data.meshes.UP_AXES`).

    A bad file (unreadable, malformed, an empty ground truth) raises, or with ``keep_going``
    is recorded in ``pairing.failed`` (id, files, error) while the other pairs are scored.
    """
    from tqdm import tqdm

    pairing = pair_inputs(pred, gt)
    rows = []
    bar = tqdm(pairing.pairs, desc="evaluate", unit="shape", file=sys.stderr, disable=not progress or len(pairing.pairs) < 2)
    for key, p, g in bar:
        try:
            rows.append(_score(key, p, g, protocol, up))
        except ShapeHandlesError as e:
            if not keep_going:
                raise
            pairing.failed.append({"id": key, "pred": str(p), "gt": str(g), "error": str(e)})
    return rows, pairing


def _score(key: str, p: Path, g: Path, protocol: Protocol, up: str) -> dict[str, Any]:
    pred_set = load_handles(p)
    gt_shape = load_shape(g, up)
    cat = pred_set.meta.get("category", gt_shape.category)
    row = {"id": key, "category": str(cat) if cat is not None else None, "pred": str(p), "gt": str(g)}
    row.update(evaluate_pair(pred_set, gt_shape, protocol))
    return row
