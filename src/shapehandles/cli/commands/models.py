"""List the parsers that ship with the package (parse --category / --handles uses them)."""

from __future__ import annotations

from typing import Annotated

import tyro


def main(json_output: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """Print one row per shipped model: name, category, handles, N, size and the IoU its card reports.

    Args:
        json_output: print one JSON line (a list of the cards' fields, with size_bytes) instead of the table.
    """
    import json

    from shapehandles.pretrained import models_dir, shipped

    models = shipped()
    if json_output:
        print(json.dumps([{**m.card, "size_bytes": m.size_bytes} for m in models]))
        return
    if not models:
        print(f"no shipped models in {models_dir()}")
        return
    rows = [("name", "category", "handles", "N", "size", "IoU")]
    for m in models:
        iou = m.card["iou"]
        rows.append((m.name, str(m.card["category"]), str(m.card["handles"]), str(m.card["num_handles"]),
                     f"{m.size_bytes / 1e6:.1f} MB", "not measured" if iou is None else f"{iou:.3f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
