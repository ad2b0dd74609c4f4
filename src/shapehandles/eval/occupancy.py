"""Inside/outside of meshes and handle sets at query points (docs/protocol.md, "Occupancy").

* A mesh: generalised winding number > 0.5 (libigl's fast winding number), which is robust
  to the small holes and self-intersections of real meshes.
* A handle set: the union of its existing handles (existence > 0.5), each by its handle
  type's own ``inside`` test (for sphere-triangles the full hull of the three balls).

The handle union is made fast without changing its value: each handle is only tested on the
points inside its axis-aligned bounding box (found by binary search on the points sorted by
``x``) that no earlier handle already claimed, with its type's optional exact pre-test and
faster inside test (``HandleType.bounds``, ``screen``, ``fast_inside``). :func:`handles_occupancy_naive` is the plain
every-handle-at-every-point reference that the tests and the benchmark compare against.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from shapehandles.eval.boxes import BoxIndex
from shapehandles.handle_file import EXISTS, HandleSet


def mesh_occupancy(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """``(N,)`` bool: the generalised winding number's magnitude above ``threshold`` at each point.

    The magnitude, because the parts of a soup come in either orientation: half the INFOMR jets
    have parts (or all faces) wound inside out, where the winding number is -1. The soup repair
    (:mod:`shapehandles.data.repair`) reads inside the same way.
    """
    import igl

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    q = np.ascontiguousarray(points, dtype=np.float64)
    return np.abs(igl.fast_winding_number(v, f, q)) > threshold


class PointIndex(BoxIndex):
    """A :class:`~shapehandles.eval.boxes.BoxIndex` that also holds its points as a tensor."""

    def __init__(self, points: np.ndarray, dtype: torch.dtype = torch.float64):
        super().__init__(points)
        self.tensor = torch.tensor(self.points, dtype=dtype)


def handles_occupancy(
    handles: HandleSet,
    points: np.ndarray | PointIndex,
    threshold: float = EXISTS,
    owner: np.ndarray | None = None,
) -> np.ndarray:
    """``(N,)`` bool: inside the union of the handles with existence > ``threshold``.

    ``owner`` (optional, ``(N,)`` int, indices into the *existing* handles, -1 for none)
    excludes each point's own handle: used to find surface samples of one handle that lie
    inside another. Equal to :func:`handles_occupancy_naive` (tested).
    """
    index = points if isinstance(points, PointIndex) else PointIndex(points)
    hs = handles.existing(threshold)
    occ = np.zeros(len(index), dtype=bool)
    if len(hs) == 0:
        return occ
    ht = hs.handle_type
    params = torch.as_tensor(hs.params, dtype=index.tensor.dtype)
    box = ht.bounds(hs.params) if ht.bounds is not None else None
    screen = ht.screen
    inside = ht.fast_inside or ht.inside
    everything = np.arange(len(index))
    with torch.no_grad(), _single_thread():
        for k in range(len(hs)):
            cand = everything if box is None else index.in_box(box[k, 0], box[k, 1])
            cand = cand[~occ[cand]]
            if owner is not None:
                cand = cand[owner[cand] != k]
            if len(cand) == 0:
                continue
            if screen is not None:
                sure, undecided = screen(index.points[cand], hs.params[k])
                occ[cand[sure]] = True
                cand = cand[undecided]
                if len(cand) == 0:
                    continue
            occ[cand] = inside(index.tensor[cand], params[k]).numpy()
    return occ


@contextlib.contextmanager
def _single_thread():
    """Per-handle tensors are small: torch's intra-op threads only add synchronisation (2x on 2 cores)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def handles_occupancy_naive(handles: HandleSet, points: np.ndarray, threshold: float = EXISTS) -> np.ndarray:
    """Reference: every existing handle's ``inside`` at every point, in float64, then any."""
    hs = handles.existing(threshold)
    if len(hs) == 0:
        return np.zeros(len(points), dtype=bool)
    p = torch.tensor(np.asarray(points), dtype=torch.float64)
    prm = torch.as_tensor(hs.params, dtype=torch.float64)
    with torch.no_grad():
        return hs.handle_type.inside(p[None], prm).any(dim=0).numpy()


__all__ = ["PointIndex", "handles_occupancy", "handles_occupancy_naive", "mesh_occupancy"]
