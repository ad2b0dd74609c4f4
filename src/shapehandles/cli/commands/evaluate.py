"""Score handle files against ground-truth meshes or handle files (IoU, voxel IoU, Chamfer, F-score).

Files are paired by file stem (the shape id); a single file on both sides is one pair. The
per-category table is printed; ``--out report.json`` also writes the per-shape JSON report
and ``report.md`` beside it; ``--montage`` adds a PNG per category. A pair that cannot be
scored (a malformed file) does not stop the others: it is listed in the report and on stderr,
and the exit code is 2. The protocol is fixed: see docs/protocol.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

from shapehandles.up_axis import UpAxis


def main(
    pred: Path,
    gt: Path,
    out: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None,
    montage: bool = False,
    quiet: bool = False,
    up: UpAxis = "y",
) -> None:
    """Evaluate predictions against ground truth.

    Args:
        pred: A handle file, or a folder of them (searched recursively).
        gt: A mesh or handle file, or a folder of them (searched recursively).
        out: Where to write the JSON report (the Markdown table goes beside it as .md).
        montage: Also write montage_<category>.png (ground truth | prediction) beside the report (needs --out).
        quiet: No progress bar.
        up: the ground-truth meshes' axis that points up, turned to +Y (z for Z-up CAD / Blender / TOSCA; write negative ones as --up=-z).
    """
    import sys

    from shapehandles.cli.guards import output_file
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.eval.evaluator import evaluate
    from shapehandles.eval.report import build_report, markdown, write_report

    if montage and out is None:
        raise ShapeHandlesError("--montage needs --out (the pictures are written beside the report)")
    if out is not None:
        output_file(out, (".json",), inputs=(pred, gt))
        output_file(out.with_suffix(".md"), (".md",), inputs=(pred, gt))
    rows, pairing = evaluate(pred, gt, progress=not quiet, keep_going=True, up=up)
    report = build_report(rows, str(pred), str(gt), pairing.unmatched_gt, failed=pairing.failed, up=up)
    if pairing.unmatched_gt and not quiet:
        print(f"note: {len(pairing.unmatched_gt)} ground-truth shape(s) have no prediction and were not scored", file=sys.stderr)
    if out is not None:
        write_report(report, out)
    if montage and rows:
        from shapehandles.eval.montage import montages

        montages(rows, Path(out).parent, up=up)
    print(markdown(report), end="")
    if pairing.failed:
        first = pairing.failed[0]
        named = first["pred"] in first["error"] or first["gt"] in first["error"]
        why = first["error"] if named else f"{first['pred']} vs {first['gt']}: {first['error']}"
        more = f" (and {len(pairing.failed) - 1} more)" if len(pairing.failed) > 1 else ""
        where = f", all listed in {out}" if out is not None else ""
        raise ShapeHandlesError(
            f"{len(pairing.failed)} of {len(pairing.pairs)} pair(s) could not be scored{where}: {why}{more}"
        )
