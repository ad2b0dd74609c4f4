"""PartNet (Mo et al. 2019): ``data_v0/<anno_id>/`` with ``result_after_merging.json``, ``objs/``, ``meta.json``.

``result_after_merging.json`` is a list holding the root of the part hierarchy; every node has
``name``, ``id``, ``objs`` (the ``objs/<name>.obj`` meshes under it) and, unless it is a leaf,
``children``. Parts here are the **leaves** of the hierarchy (the finest annotated parts,
as in the paper's "18 parts per chair on average"); an obj no leaf claims becomes a part of
its own. The official split is read from ``stats/train_val_test_split/<Cat>.<split>.json``
(lists of ``{"anno_id": ...}``) next to ``data_v0`` when present.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from shapehandles.data.meshes import MESH_SUFFIXES, mesh_from_arrays, read_mesh
from shapehandles.data.sources.base import SPLITS, Item, Shape, concat_parts, is_hidden
from shapehandles.errors import ShapeHandlesError

NAME = "partnet"
HIERARCHY = "result_after_merging.json"


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ShapeHandlesError(f"cannot read {path}: {e}") from None


def leaf_parts(tree) -> list[tuple[str, list[str]]]:
    """``[(part name, [obj names])]`` for the leaves of a ``result_after_merging.json`` tree."""
    roots = tree if isinstance(tree, list) else [tree]
    out: list[tuple[str, list[str]]] = []

    def walk(node) -> None:
        if not isinstance(node, dict):
            raise ShapeHandlesError(f"{HIERARCHY}: a node is not an object")
        kids = node.get("children") or []
        if kids:
            for k in kids:
                walk(k)
        elif node.get("objs"):
            out.append((str(node.get("name", node.get("text", "part"))), [str(o) for o in node["objs"]]))

    for r in roots:
        walk(r)
    claimed = {o for _, objs in out for o in objs}
    for r in roots:  # objs under the root that no leaf lists
        for o in r.get("objs") or []:
            if str(o) not in claimed:
                out.append(("unlabelled", [str(o)]))
                claimed.add(str(o))
    return out


def part_meshes_from_folder(folder: Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[str]]:
    """The parts of one shape given as a folder: a PartNet shape folder (``objs/`` + hierarchy),
    an ``objs/`` folder whose parent holds the hierarchy, or any folder of meshes (one part each).

    Returns ``([(V, F) per part], part names)`` in the files' coordinates.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ShapeHandlesError(f"segmentation folder not found: {folder}")
    hier = next((p for p in (folder / HIERARCHY, folder.parent / HIERARCHY) if p.is_file()), None)
    if hier is not None:
        objs = hier.parent / "objs"
        parts, names = [], []
        for name, obj_names in leaf_parts(_read_json(hier)):
            pieces = [read_mesh(objs / f"{o}.obj") for o in obj_names]
            v, f, _ = concat_parts(pieces)
            parts.append((v, f))
            names.append(name)
        if not parts:
            raise ShapeHandlesError(f"{hier}: the hierarchy lists no part meshes")
        return parts, names
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES and not is_hidden(p.name))
    if not files:
        raise ShapeHandlesError(f"{folder}: no {HIERARCHY} and no part meshes ({', '.join(MESH_SUFFIXES)})")
    return [read_mesh(p) for p in files], [p.stem for p in files]


def _data_dir(root: Path) -> Path:
    root = Path(root)
    if (root / "data_v0").is_dir():
        return root / "data_v0"
    if not root.is_dir():
        raise ShapeHandlesError(f"PartNet folder not found: {root}")
    return root


@lru_cache(maxsize=4)
def official_splits(data_dir: str) -> dict[str, str]:
    """anno_id -> split from ``stats/train_val_test_split/*.{train,val,test}.json`` (empty when absent)."""
    d = Path(data_dir)
    out: dict[str, str] = {}
    for stats in (d.parent / "stats" / "train_val_test_split", d / "stats" / "train_val_test_split"):
        for split in SPLITS:
            for f in sorted(stats.glob(f"*.{split}.json")):
                for entry in _read_json(f):
                    if isinstance(entry, dict) and "anno_id" in entry:
                        out[str(entry["anno_id"])] = split
    return out


def list_items(root: Path) -> list[Item]:
    data = _data_dir(root)
    splits = official_splits(str(data))
    items = []
    for d in sorted(p.parent for p in data.glob(f"*/{HIERARCHY}")):
        meta_file = d / "meta.json"
        meta = _read_json(meta_file) if meta_file.is_file() else {}
        cat = str(meta.get("model_cat", "")).lower() if isinstance(meta, dict) else ""
        if not cat:
            tree = _read_json(d / HIERARCHY)
            cat = str((tree[0] if isinstance(tree, list) and tree else {}).get("name", "unknown")).lower()
        items.append(Item(f"partnet_{d.name}", cat, NAME, str(d), split=splits.get(d.name)))
    if not items:
        raise ShapeHandlesError(f"{data}: no PartNet shapes (expected <anno_id>/{HIERARCHY})")
    return items


def load(item: Item) -> Shape:
    parts, names = part_meshes_from_folder(Path(item.path))
    v, f, labels = concat_parts(parts)
    mesh = mesh_from_arrays(v, f, where=item.path)
    return Shape(mesh, labels, meta={"part_names": names})
