"""Contact sheets for labelling up axes by eye (``src/shapehandles/orient/labels.json``).

Each mesh is one row of three orthographic point projections whose vertical is +X, +Y and +Z of
the file (up on the page is that axis's positive direction; points coloured by the third coordinate).
The labeller picks the panel in which the shape stands upright, or hangs upside down (then the
axis's negative), and leaves out meshes whose up axis is unclear.

``--shaded`` checks labels instead: each labelled mesh is turned upright by its label and drawn
shaded from the side and the front (``viz.render``), four meshes a row, so one hanging upside down
(wheels or fins pointing up, feet in the air) stands out. Point projections hide that sign; this
view found 18 flipped airplanes.

    .venv/bin/python scripts/orient_views.py infomr/Biplane [--unlabelled] [--keys STEM ...] [--rows 6] [--dpi 80] -o /tmp/views
    .venv/bin/python scripts/orient_views.py infomr/Biplane --shaded [--keys STEM ...] -o /tmp/views
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from shapehandles.data.meshes import read_mesh, sample_surface
from shapehandles.data.paths import data_root
from shapehandles.orient.dataset import LABELS, SUFFIX

POINTS = 3000


def mesh_paths(folder: str, unlabelled: bool) -> list[tuple[str, Path]]:
    """``(key, path)`` of every mesh in a ``<data set>/<category>`` folder, optionally only those without a label."""
    source, cls = folder.split("/")
    d = data_root() / source / cls / ("off" if source == "psb" else "")
    labels = json.loads(LABELS.read_text())["labels"]
    keys = [(f"{folder}/{p.stem}", p) for p in sorted(d.glob(f"*.{SUFFIX[source]}"))]
    return [(k, p) for k, p in keys if not (unlabelled and k in labels)]


def draw_row(axes, key: str, points: np.ndarray) -> None:
    """Three panels: vertical +X, +Y, +Z, horizontal the next axis, depth the remaining one."""
    p = points - 0.5 * (points.min(0) + points.max(0))
    r = float(np.abs(p).max())
    for a, ax in enumerate(axes):
        h, d = (a + 1) % 3, (a + 2) % 3
        ax.scatter(p[:, h], p[:, a], s=0.6, c=p[:, d], cmap="viridis", linewidths=0)
        ax.set_xlim(-r, r)
        ax.set_ylim(-r, r)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{key}  up=+{'xyz'[a]}", fontsize=7)


def shaded_sheets(meshes: list[tuple[str, Path]], out: Path, folder: str, rows: int, per_row: int = 4) -> None:
    """Labelled meshes upright by their label, two shaded views each (side, front), ``per_row`` a row."""
    from PIL import Image, ImageDraw

    from shapehandles.data.meshes import normalise
    from shapehandles.up_axis import UP_ROWS
    from shapehandles.viz.render import render_mesh, save_png

    labels = json.loads(LABELS.read_text())["labels"]
    tiles = []
    for key, path in meshes:
        if key not in labels:
            continue
        v, f = read_mesh(path)
        v = normalise(v @ np.array(UP_ROWS[labels[key]], float).T)[0]
        im = Image.fromarray(np.concatenate([render_mesh(v, f, (170, 170), view)[..., :3] for view in ("90,8", "0,8")], 1))
        ImageDraw.Draw(im).text((3, 3), f"{path.stem} {labels[key]}", fill=(200, 0, 0))
        tiles.append(np.asarray(im))
    if not tiles:
        return
    blank = np.full_like(tiles[0], 255)
    lines = [np.concatenate((tiles[i:i + per_row] + [blank] * per_row)[:per_row], 1) for i in range(0, len(tiles), per_row)]
    for start in range(0, len(lines), rows):
        name = out / f"{folder.replace('/', '_')}_shaded_{start // rows:03d}.png"
        save_png(np.concatenate(lines[start:start + rows], 0), name)
        print(name)


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="<data set>/<category>, e.g. infomr/Biplane")
    ap.add_argument("--unlabelled", action="store_true", help="only meshes without a label")
    ap.add_argument("--keys", nargs="*", help="only these file stems")
    ap.add_argument("--rows", type=int, default=6)
    ap.add_argument("--dpi", type=int, default=80)
    ap.add_argument("--shaded", action="store_true", help="check labels: labelled meshes upright by their label, shaded")
    ap.add_argument("-o", "--out", type=Path, default=Path("/tmp/orient_views"))
    args = ap.parse_args()
    meshes = [(k, p) for k, p in mesh_paths(args.folder, args.unlabelled) if not args.keys or p.stem in args.keys]
    args.out.mkdir(parents=True, exist_ok=True)
    if args.shaded:
        shaded_sheets(meshes, args.out, args.folder, args.rows)
        return
    for start in range(0, len(meshes), args.rows):
        chunk = meshes[start:start + args.rows]
        fig, grid = plt.subplots(len(chunk), 3, figsize=(7.5, 2.5 * len(chunk)), squeeze=False)
        for row, (key, path) in zip(grid, chunk):
            v, f = read_mesh(path)
            draw_row(row, key, sample_surface(v, f, POINTS, seed=0))
        fig.tight_layout()
        name = args.out / f"{args.folder.replace('/', '_')}_{start // args.rows:03d}.png"
        fig.savefig(name, dpi=args.dpi)
        plt.close(fig)
        print(name)


if __name__ == "__main__":
    main()
