"""A folder of the user's own meshes (searched recursively for OBJ/OFF/PLY/STL/GLB/GLTF).

Cuboids need a segmentation: a sidecar ``<mesh stem>.seg`` (one integer per face, PSB style;
for polygon meshes one per polygon or per triangle) next to the mesh. Sphere-meshes need none. The category is the mesh's first sub-folder
under the root (``misc`` for meshes directly in it). Hidden files and folders, macOS resource
forks (``._*``) and ``__MACOSX`` folders are skipped. No official split.
"""

from __future__ import annotations

from pathlib import Path

from shapehandles.data.cuboids import read_seg
from shapehandles.data.meshes import MESH_SUFFIXES, load_mesh
from shapehandles.data.sources.base import Item, Shape, is_hidden, safe_id
from shapehandles.errors import ShapeHandlesError

NAME = "folder"


def list_items(root: Path) -> list[Item]:
    root = Path(root)
    if not root.is_dir():
        raise ShapeHandlesError(f"mesh folder not found: {root}")
    files = sorted(p for p in root.rglob("*")
                   if p.suffix.lower() in MESH_SUFFIXES and not is_hidden(p.relative_to(root)) and p.is_file())
    if not files:
        raise ShapeHandlesError(f"{root}: no mesh files ({', '.join(MESH_SUFFIXES)})")
    items, seen = [], set()
    for p in files:
        rel = p.relative_to(root)
        sid = safe_id(str(rel.with_suffix("")))
        if sid in seen:  # chair.obj and chair.ply in one folder
            sid = safe_id(str(rel))
        seen.add(sid)
        cat = rel.parts[0] if len(rel.parts) > 1 else "misc"
        items.append(Item(sid, cat, NAME, str(p)))
    return items


def load(item: Item) -> Shape:
    path = Path(item.path)
    mesh = load_mesh(path)
    seg = path.with_suffix(".seg")
    labels = read_seg(seg, len(mesh.faces), mesh.face_map) if seg.is_file() else None
    return Shape(mesh, labels, meta={"segmentation": seg.name} if labels is not None else {})
