"""The metrics log (``metrics.jsonl``, one JSON object per logged step) and the loss-curve PNG."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError


def read(path: Path) -> list[dict[str, Any]]:
    """The rows of a metrics log (a torn last line from a killed run is skipped)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def truncate(path: Path, step: int) -> None:
    """Keep the rows up to global ``step`` (what a resumed run has; later rows are redone)."""
    rows = [r for r in read(path) if r["step"] <= step]
    atomic.write_text(path, "".join(json.dumps(r) + "\n" for r in rows))


def append(path: Path, row: dict[str, Any]) -> None:
    """Add one row; a failed write (a full disk) is one clear error naming the log."""
    try:
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")
    except OSError as e:
        raise ShapeHandlesError(f"cannot write {path}: {e.strerror or e}") from None


def plot(rows: list[dict[str, Any]], path: Path, title: str) -> Path:
    """Loss terms against the global step, one line per term, stage changes marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    steps = [r["step"] for r in rows]
    for term in ("loss", "coverage", "precision", "regulariser"):
        if rows and term in rows[0]:
            ax.plot(steps, [r[term] for r in rows], label=term, lw=1.2)
    for prev, cur in zip(rows, rows[1:]):
        if cur["stage"] != prev["stage"]:
            ax.axvline(cur["step"], color="grey", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
