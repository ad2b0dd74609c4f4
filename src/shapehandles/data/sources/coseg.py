"""COSEG chairs (Wang et al. 2012; Sidi et al. 2011) in MeshCNN's form (Hanocka et al. 2019).

``<root>/meshes/<id>.obj`` and ``<root>/seg/<id>.eseg``: one part label per line, one line per
undirected **edge**. Edge ``k`` is the ``k``-th distinct edge met walking the file's faces in
order and, in each face ``(a, b, c)``, its edges ``(a, b), (b, c), (c, a)`` (a polygon: every
side in turn). The edge order is computed on the file's own faces, before any triangulation.

A face's label is the majority of its edges' labels; a tie (three different labels) goes to
the smallest. Labels are semantic (1-3 mean the same kind of part on every chair), but a
label may cover several pieces (four legs), so each connected component of a label's faces
(connected through shared vertices) becomes one part. The chairs are +Y up like the
canonical frame. No official split (seeded, as for ``folder``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapehandles.data.cuboids import split_components
from shapehandles.data.meshes import load_mesh
from shapehandles.data.polygons import read_obj_polygons
from shapehandles.data.sources.base import Item, Shape, is_hidden
from shapehandles.errors import ShapeHandlesError

NAME = "coseg"
CATEGORY = "chair"


def default_root() -> Path:
    from shapehandles.data.paths import data_root

    return data_root() / "coseg_chairs"


def list_items(root: Path) -> list[Item]:
    root = Path(root)
    for sub in ("meshes", "seg"):
        if not (root / sub).is_dir():
            raise ShapeHandlesError(f"{root}: no {sub}/ folder (COSEG in MeshCNN's form: meshes/<id>.obj and seg/<id>.eseg)")
    objs = sorted((p for p in (root / "meshes").glob("*.obj") if not is_hidden(p.name)), key=lambda p: (len(p.stem), p.stem))
    if not objs:
        raise ShapeHandlesError(f"{root / 'meshes'}: no .obj meshes")
    return [Item(f"coseg_{p.stem}", CATEGORY, NAME, str(p)) for p in objs]


def edge_index(polygons: list[list[int]]) -> tuple[np.ndarray, np.ndarray, int]:
    """MeshCNN's edge numbering of ``polygons`` (file order): ``(edge ids of every side, owning
    polygon of every side, number of distinct edges)``; sides run ``(p0, p1), (p1, p2), ..., (pn, p0)``."""
    a = np.concatenate([np.asarray(p, np.int64) for p in polygons]) if polygons else np.zeros(0, np.int64)
    sizes = np.array([len(p) for p in polygons], np.int64)
    owner = np.repeat(np.arange(len(polygons)), sizes)
    starts = np.cumsum(sizes) - sizes
    b = np.roll(a, -1)
    b[starts + sizes - 1] = a[starts]  # each polygon's last side closes back to its first corner
    keys = np.minimum(a, b) * (int(a.max(initial=0)) + 1) + np.maximum(a, b)
    uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))  # number edges by first appearance
    return rank[inverse], owner, len(uniq)


def face_labels_from_edges(polygons: list[list[int]], edge_labels: np.ndarray, where: str = "segmentation") -> np.ndarray:
    """Per-polygon labels from MeshCNN per-edge labels: the majority of its sides; ties -> the smallest label."""
    sides, owner, n_edges = edge_index(polygons)
    edge_labels = np.asarray(edge_labels, np.int64)
    if len(edge_labels) != n_edges:
        raise ShapeHandlesError(f"{where}: {len(edge_labels)} edge labels but the mesh has {n_edges} edges")
    values, codes = np.unique(edge_labels, return_inverse=True)
    votes = np.zeros((len(polygons), len(values)), np.int64)
    np.add.at(votes, (owner, codes[sides]), 1)
    return values[np.argmax(votes, axis=1)]  # argmax takes the first (smallest) of equal counts


def read_eseg(path: Path) -> np.ndarray:
    """The integer labels of an ``.eseg`` file, one per line."""
    try:
        text = path.read_text(encoding="ascii")
        return np.array([int(float(t)) for t in text.split()], np.int64)
    except FileNotFoundError:
        raise ShapeHandlesError(f"no edge segmentation {path}") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ShapeHandlesError(f"cannot read {path} as an edge segmentation ({type(e).__name__})") from None


def load(item: Item) -> Shape:
    obj = Path(item.path)
    eseg = obj.parent.parent / "seg" / f"{obj.stem}.eseg"
    mesh = load_mesh(obj)
    _, polygons = read_obj_polygons(obj.read_bytes(), str(obj))
    labels = face_labels_from_edges(polygons, read_eseg(eseg), str(eseg))
    if mesh.face_map is not None:
        labels = mesh.face_map.expand(labels)
    elif len(labels) != len(mesh.faces):
        raise ShapeHandlesError(f"{obj}: {len(polygons)} faces in the file but {len(mesh.faces)} loaded")
    parts, part_labels = split_components(mesh.faces, labels)
    return Shape(mesh, parts, meta={"segmentation": eseg.name, "parts": int(len(part_labels)),
                                    "part_labels": [int(x) for x in part_labels]})
