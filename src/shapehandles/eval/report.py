"""Evaluation reports: per-shape rows, per-category means, JSON and a Markdown table."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.eval.protocol import PROTOCOL, Protocol

METRICS = ("iou", "voxel_iou", "chamfer_l1", "chamfer_l2", "fscore", "handles", "eval_seconds", "method_seconds")
_HEADERS = {
    "iou": "IoU",
    "voxel_iou": "voxel IoU 32³",
    "chamfer_l1": "CD-L1",
    "chamfer_l2": "CD-L2",
    "fscore": "F@0.02",
    "handles": "handles",
    "eval_seconds": "eval s/shape",
    "method_seconds": "method s/shape",
}
ALL = "all"
UNCATEGORISED = "-"


def machine() -> str:
    """The CPU model and core count, for the report's timing line."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} logical cores"


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and not math.isnan(r[key])]
    return float(np.mean(vals)) if vals else None


def summarise(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Means of every metric per category and over all rows (``"all"``).

    Chamfer is undefined for a prediction with no existing handles; such rows are left out
    of the Chamfer means and counted in ``empty``.
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r.get("category") or UNCATEGORISED, []).append(r)
    out = {}
    for name, rs in [*sorted(groups.items()), (ALL, rows)]:
        s: dict[str, Any] = {"n": len(rs), "empty": sum(1 for r in rs if r.get("handles") == 0)}
        for m in METRICS:
            v = _mean(rs, m)
            if v is not None:
                s[m] = v
        out[name] = s
    return out


def clean_json(x: Any) -> Any:
    """NaN -> None so that the JSON is strict."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: clean_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [clean_json(v) for v in x]
    return x


def build_report(
    rows: list[dict[str, Any]],
    pred: str,
    gt: str,
    unmatched_gt: list[str],
    protocol: Protocol = PROTOCOL,
    failed: list[dict[str, str]] | None = None,
    up: str = "y",
) -> dict[str, Any]:
    """The report; ``failed`` lists the pairs that could not be scored (id, files, error); ``up``
    is the ground-truth meshes' up axis the scores were computed with (``--up``)."""
    return clean_json(
        {
            "protocol": {"name": protocol.name(), **protocol.__dict__},
            "machine": machine(),
            "units": "canonical frame (bounding-box centred, farthest vertex at distance 1); Chamfer-L2 is squared",
            "pred": pred,
            "gt": gt,
            "up": up,
            "unmatched_gt": unmatched_gt,
            "failed": failed or [],
            "categories": summarise(rows),
            "rows": rows,
        }
    )


def _fmt(v: Any, key: str) -> str:
    if v is None:
        return "–"
    if key == "handles":
        return f"{v:.1f}"
    if key.startswith("chamfer"):
        return f"{v:.4f}"
    if key.endswith("seconds"):
        return f"{v:.2f}"
    return f"{v:.3f}"


def markdown(report: dict[str, Any]) -> str:
    """The per-category table (means), with the protocol, units and machine under it."""
    cats = report["categories"]
    keys = [m for m in METRICS if any(m in s for s in cats.values())]
    lines = [
        "| category | n | " + " | ".join(_HEADERS[k] for k in keys) + " |",
        "|---|---:|" + "---:|" * len(keys),
    ]
    for name, s in cats.items():
        lines.append(f"| {name} | {s['n']} | " + " | ".join(_fmt(s.get(k), k) for k in keys) + " |")
    lines += [
        "",
        f"Protocol {report['protocol']['name']} (docs/protocol.md). Units: {report['units']}. "
        f"Times on {report['machine']}.",
    ]
    empty = sum(s["empty"] for n, s in cats.items() if n != ALL)
    if empty:
        lines.append(f"{empty} prediction(s) had no existing handle: IoU 0, left out of the Chamfer means.")
    failed = report.get("failed") or []
    if failed:
        lines.append(f"{len(failed)} pair(s) could not be scored and are not in the means:")
        lines += [f"- {f['pred']} vs {f['gt']}: {' '.join(f['error'].split())}" for f in failed]
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], path: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``path`` (JSON) and the Markdown table beside it (same stem, ``.md``), atomically."""
    p = Path(path)
    if p.suffix.lower() != ".json":
        raise ShapeHandlesError(f"report {p} must be a .json file (the Markdown table goes beside it as .md)")
    md = p.with_suffix(".md")
    atomic.write_text(p, json.dumps(report, indent=1) + "\n")
    atomic.write_text(md, markdown(report))
    return p, md
