"""Princeton Segmentation Benchmark: ``<cat>/off/<id>.off`` and ``<cat>/seg/<id>/<id>_<k>.seg``.

Each mesh has several human segmentations (one integer per face). The rule used here:
take the segmentation whose segment count is the (lower) median of that mesh's valid
segmentations, ties broken by the smallest ``k``. PSB has no official split and no common
up axis (meshes are used as they are).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from shapehandles.data.cuboids import read_seg
from shapehandles.data.meshes import load_mesh
from shapehandles.data.polygons import FaceMap
from shapehandles.data.sources.base import Item, Shape, is_hidden
from shapehandles.errors import ShapeHandlesError

NAME = "psb"
CATEGORIES = ("airplane", "chair", "table", "fourleg")


def default_root() -> Path:
    from shapehandles.data.paths import data_root

    return data_root() / "psb"


def list_items(root: Path) -> list[Item]:
    root = Path(root)
    cats = sorted(p.parent.name for p in root.glob("*/off") if p.is_dir())
    if not cats:
        raise ShapeHandlesError(f"{root}: not a PSB folder (expected <category>/off/<id>.off)")
    items = []
    for cat in cats:
        offs = (p for p in (root / cat / "off").glob("*.off") if not is_hidden(p.name))
        for off in sorted(offs, key=lambda p: (len(p.stem), p.stem)):
            items.append(Item(f"psb_{cat}_{off.stem}", cat, NAME, str(off)))
    return items


def seg_files(off: Path) -> list[Path]:
    """The segmentations of mesh ``<cat>/off/<id>.off``: ``<cat>/seg/<id>/<id>_<k>.seg`` by ``k``."""
    mesh_id = off.stem
    files = (off.parent.parent / "seg" / mesh_id).glob(f"{mesh_id}_*.seg")
    pat = re.compile(rf"{re.escape(mesh_id)}_(\d+)\.seg$")
    keyed = [(int(m.group(1)), f) for f in files if (m := pat.search(f.name))]
    return [f for _, f in sorted(keyed)]


def choose_segmentation(files: list[Path], num_faces: int, face_map: FaceMap | None = None) -> tuple[Path, np.ndarray]:
    """The valid segmentation with the (lower) median segment count; ties -> first in ``files``."""
    valid = []
    for f in files:
        try:
            labels = read_seg(f, num_faces, face_map)
        except ShapeHandlesError:
            continue
        valid.append((len(np.unique(labels)), len(valid), f, labels))
    if not valid:
        where = files[0].parent if files else "(no .seg files)"
        raise ShapeHandlesError(f"no segmentation matching the mesh's {num_faces} faces in {where}")
    valid.sort(key=lambda t: (t[0], t[1]))
    _, _, f, labels = valid[(len(valid) - 1) // 2]
    return f, labels


def load(item: Item) -> Shape:
    off = Path(item.path)
    mesh = load_mesh(off)
    files = seg_files(off)
    if not files:
        raise ShapeHandlesError(f"no segmentation files in {off.parent.parent / 'seg' / off.stem}")
    seg, labels = choose_segmentation(files, len(mesh.faces), mesh.face_map)
    return Shape(mesh, labels, meta={"segmentation": seg.name, "segments": int(len(np.unique(labels)))})
