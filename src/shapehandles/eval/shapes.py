"""Ground-truth and predicted shapes as the evaluator sees them, all in the canonical frame.

A ground truth is a mesh (read with :func:`shapehandles.data.meshes.load_mesh`, which puts it
in the canonical frame) or a handle file (e.g. GRASS boxes: the union of its handles). A
prediction is a handle file. Handle parameters are in the canonical frame of the file's own
``frame``; when a prediction and its ground truth both record a frame and the two differ,
the prediction is re-expressed in the ground truth's frame (``x -> a R x + b``, by the handle
type's ``transform``; ``R`` when the frames' rotations differ) before scoring. A mesh's up
axis (``up``) sets its frame's rotation (:func:`shapehandles.data.meshes.load_mesh`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapehandles.data.meshes import MESH_SUFFIXES, Mesh, load_mesh, sample_surface
from shapehandles.errors import ShapeHandlesError
from shapehandles.eval.occupancy import PointIndex, handles_occupancy, mesh_occupancy
from shapehandles.eval.surface import sample_handles_surface
from shapehandles.handle_file import Frame, HandleSet, load_handles

HANDLE_SUFFIX = ".json"


@dataclass
class Shape:
    """A mesh or a handle set in the canonical frame, with what the report needs about it."""

    path: Path
    mesh: Mesh | None = None
    handles: HandleSet | None = None
    # occupancies and surface samples already computed: a ground truth is scored against many predictions
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def frame(self) -> Frame | None:
        return self.mesh.frame if self.mesh is not None else self.handles.frame

    @property
    def category(self) -> str | None:
        meta = self.handles.meta if self.handles is not None else {}
        cat = meta.get("category")
        return str(cat) if cat is not None else None

    def occupancy(self, index: PointIndex) -> np.ndarray:
        """Inside or not at ``index``'s points (computed once per index, read-only)."""
        key = ("occupancy", id(index))
        if key not in self._memo:
            occ = (mesh_occupancy(self.mesh.vertices, self.mesh.faces, index.points) if self.mesh is not None
                   else handles_occupancy(self.handles, index))
            occ.flags.writeable = False
            self._memo[key] = (index, occ)  # the index is held so that its id is not reused
        return self._memo[key][1]

    def surface(self, n: int, seed: int) -> np.ndarray:
        """``n`` seeded surface samples (computed once per ``(n, seed)``, read-only)."""
        key = ("surface", n, seed)
        if key not in self._memo:
            pts = (sample_surface(self.mesh.vertices, self.mesh.faces, n, seed).astype(np.float64)
                   if self.mesh is not None else sample_handles_surface(self.handles, n, seed))
            pts.flags.writeable = False
            self._memo[key] = pts
        return self._memo[key]


def load_shape(path: str | os.PathLike, up: str = "y") -> Shape:
    """A handle file (``.json``) or a mesh file (OBJ/OFF/PLY/STL/GLB/GLTF, up axis ``up``), or one clear error."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == HANDLE_SUFFIX:
        return Shape(p, handles=load_handles(p))
    if suffix in MESH_SUFFIXES:
        return Shape(p, mesh=load_mesh(p, up))
    raise ShapeHandlesError(f"cannot evaluate {p}: expected a handle file (.json) or a mesh ({', '.join(MESH_SUFFIXES)})")


def in_frame_of(pred: HandleSet, target: Frame | None, where: str) -> HandleSet:
    """``pred`` re-expressed in the canonical frame ``target`` (unchanged when either frame is absent or equal)."""
    src = pred.frame
    if src is None or target is None:
        return pred
    a = src.scale / target.scale
    rt = np.asarray(target.rotation, float)
    r = rt.T @ np.asarray(src.rotation, float)
    b = rt.T @ (np.asarray(src.center, float) - np.asarray(target.center, float)) / target.scale
    if abs(a - 1.0) < 1e-9 and np.all(np.abs(b) < 1e-9) and np.abs(r - np.eye(3)).max() < 1e-9:
        return pred
    transform = pred.handle_type.transform
    if transform is None:
        raise ShapeHandlesError(
            f"{where}: its frame differs from the ground truth's and {pred.type!r} handles cannot be re-framed"
        )
    params = transform(pred.params, r, a, b)
    return HandleSet(pred.type, params, pred.existence.copy(), target, dict(pred.meta))
