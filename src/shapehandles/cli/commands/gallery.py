"""Lay many handle files out in one grid PNG (samples, a category's parses), captioned by file name."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import tyro


def main(
    handles: tyro.conf.Positional[list[Path]],
    output: Annotated[Path, tyro.conf.arg(aliases=("-o",))],
    cols: Optional[int] = None,
    cell: tuple[int, int] = (256, 256),
    view: str = "iso",
    title: Optional[str] = None,
    captions: bool = True,
) -> None:
    """Render every handle file and write them as a grid.

    Args:
        handles: shapehandles/1 handle files, in grid order (row by row).
        output: the PNG to write (.png).
        cols: pictures per row (default: a near-square grid).
        cell: width and height of one picture.
        view: camera (see 'shapehandles render --help').
        title: a line of text above the grid.
        captions: write each file's name under its picture.
    """
    from shapehandles.cli.guards import output_file
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.handle_file import load_handles
    from shapehandles.viz.gallery import handles_grid
    from shapehandles.viz.render import parse_view, save_png

    output_file(output, (".png",), inputs=handles)
    parse_view(view)
    if cols is not None and cols < 1:
        raise ShapeHandlesError(f"--cols must be at least 1, got {cols}")
    sets = [load_handles(p) for p in handles]
    caps = [p.stem for p in handles] if captions else None
    save_png(handles_grid(sets, caps, cols, cell, view, title), output)
    print(f"wrote {output} ({len(sets)} handle sets)")
