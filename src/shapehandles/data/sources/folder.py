"""A folder of the user's own meshes (searched recursively for OBJ/OFF/PLY/STL/GLB/GLTF).

Cuboids need a segmentation: a sidecar ``<mesh stem>.seg`` (one integer per face, PSB style;
for polygon meshes one per polygon or per triangle) next to the mesh. Sphere-meshes need none. The category is the mesh's first sub-folder
under the root (``misc`` for meshes directly in it), renamed by a category map (``Jet=airplane,...``;
the built-in :data:`INFOMR` map is used when every class folder is an ``infomr`` class), or one
``category`` for every mesh (a flat folder such as TOSCA). The folder name is kept in the shape's
meta as ``class``. Hidden files and folders, macOS resource forks (``._*``) and ``__MACOSX``
folders are skipped. No official split.
"""

from __future__ import annotations

import os
from pathlib import Path

from shapehandles.data.cuboids import read_seg
from shapehandles.data.meshes import MESH_SUFFIXES, load_mesh
from shapehandles.data.sources.base import Item, Shape, is_hidden, safe_id
from shapehandles.errors import ShapeHandlesError

NAME = "folder"
FLAT = "misc"  # the category of meshes directly in the root
# the infomr course database's classes (data README) -> the categories of the other sources
INFOMR = {"Jet": "airplane", "Biplane": "airplane", "Monoplane": "airplane", "NonWheelChair": "chair",
          "RectangleTable": "table", "RoundTable": "table", "Quadruped": "animal"}
BUILT_IN_MAPS = {"infomr": INFOMR}


def parse_category_map(text: str) -> dict[str, str]:
    """``--category-map``: ``Folder=category,...`` or the name of a built-in map (``infomr``)."""
    if text in BUILT_IN_MAPS:
        return dict(BUILT_IN_MAPS[text])
    out: dict[str, str] = {}
    for entry in text.split(","):
        key, sep, value = (s.strip() for s in entry.partition("="))
        if not (sep and key and value) or "=" in value or safe_id(value) != value:
            raise ShapeHandlesError(f"--category-map: {entry.strip()!r} is not FOLDER=category (e.g. Jet=airplane,Biplane=airplane;"
                                    f" built-in: {', '.join(BUILT_IN_MAPS)})")
        out[key] = value
    return out


def list_items(root: Path, category: str | None = None, category_map: str | None = None) -> list[Item]:
    """The meshes under ``root``, categorised as the module docstring says (``category`` and
    ``category_map`` exclude each other)."""
    root = Path(root)
    if category is not None and category_map is not None:
        raise ShapeHandlesError("--category and --category-map exclude each other: give one")
    if category is not None and (not category or safe_id(category) != category):
        raise ShapeHandlesError(f"--category must be a plain name (letters, digits, . _ -), got {category!r}")
    mapping = parse_category_map(category_map) if category_map is not None else None
    if not root.is_dir():
        raise ShapeHandlesError(f"mesh folder not found: {root}")
    files = sorted(p for p in _walk(root)
                   if p.suffix.lower() in MESH_SUFFIXES and not is_hidden(p.relative_to(root)) and p.is_file())
    if not files:
        raise ShapeHandlesError(f"{root}: no mesh files ({', '.join(MESH_SUFFIXES)})")
    classes = [p.relative_to(root).parts[0] if len(p.relative_to(root).parts) > 1 else None for p in files]
    if mapping is None and category is None and set(classes) <= set(INFOMR):
        mapping = INFOMR  # the infomr set's layout: map its classes without being asked
    items, seen = [], set()
    for p, cls in zip(files, classes):
        rel = p.relative_to(root)
        sid = safe_id(str(rel.with_suffix("")))
        if sid in seen:  # chair.obj and chair.ply in one folder
            sid = safe_id(str(rel))
        seen.add(sid)
        cat = category or ((mapping or {}).get(cls, cls) if cls is not None else FLAT)
        items.append(Item(sid, cat, NAME, str(p), source_class=cls))
    return items


def _walk(root: Path) -> list[Path]:
    """Every file under ``root``, following symlinked folders (a class folder linked in from
    elsewhere counts as its own), each real folder once so a link cycle ends."""
    out, seen = [], set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        out += [Path(dirpath) / f for f in filenames]
    return out


def load(item: Item) -> Shape:
    path = Path(item.path)
    mesh = load_mesh(path)
    seg = path.with_suffix(".seg")
    labels = read_seg(seg, len(mesh.faces), mesh.face_map) if seg.is_file() else None
    meta = {"segmentation": seg.name} if labels is not None else {}
    return Shape(mesh, labels, meta={**meta, **({"class": item.source_class} if item.source_class else {})})
