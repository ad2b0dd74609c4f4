"""The editor's state without a browser: the current handle set, edits, undo and save.

Every browser action goes through :class:`EditorState`, so the logic is testable on its
own and the viser wiring (:mod:`shapehandles.editor.app`) only moves values between
widgets and this object. Cuboids are edited as a pose (centre + rotation, which a gizmo
gives as a position and a ``wxyz`` quaternion) plus half-extents, and so are superquadrics
(their first 12 parameters are a cuboid's), plus their two shape exponents; sphere-triangles as
three sphere centres plus three radii. Coordinates are the file's canonical frame.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS, HandleSet, save_handles

BOX_LAYOUT_TYPES = ("cuboid", "superquadric")  # c, l, r1, r2 first: edited by pose and half-extents
EDITABLE_TYPES = (*BOX_LAYOUT_TYPES, "sphere_triangle")
MIN_SIZE = 1e-3  # smallest half-extent / radius an edit may set
EXPONENT_RANGE = (0.1, 2.0)  # what a superquadric exponent edit may set (files allow (0, 2])


# --- conversions between handle parameters and gizmo poses ------------------------------


def _finite(x, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ShapeHandlesError(f"{what} must be {n} finite numbers, got {np.asarray(x).tolist()}")
    return a


def rotation_matrix(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """The 6D rotation's matrix (columns = box axes), as :mod:`shapehandles.kernels.rotation`."""
    import torch

    from shapehandles.kernels.rotation import rotation_6d_to_matrix

    return rotation_6d_to_matrix(torch.as_tensor(r1, dtype=torch.float64), torch.as_tensor(r2, dtype=torch.float64)).numpy()


def matrix_to_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix, with ``w >= 0``."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat(scalar_first=True)
    return q if q[0] >= 0 else -q


def wxyz_to_matrix(wxyz) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)``; it need not be normalised, but not zero."""
    q = _finite(wxyz, 4, "a rotation quaternion")
    if np.linalg.norm(q) < 1e-12:
        raise ShapeHandlesError("a rotation quaternion must not be zero")
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def cuboid_pose(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gizmo pose ``(position (3,), wxyz (4,))`` of a cuboid ``(12,)`` or superquadric: its centre and rotation."""
    return np.array(params[0:3], dtype=np.float64), matrix_to_wxyz(rotation_matrix(params[6:9], params[9:12]))


def cuboid_with_pose(params: np.ndarray, position, wxyz) -> np.ndarray:
    """The cuboid moved to a gizmo pose: ``c = position``; ``r1, r2`` = the pose's first two axes."""
    R = wxyz_to_matrix(wxyz)
    out = np.array(params, dtype=np.float64)
    out[0:3] = _finite(position, 3, "a cuboid centre")
    out[6:9], out[9:12] = R[:, 0], R[:, 1]
    return out


def cuboid_with_half_extents(params: np.ndarray, half_extents) -> np.ndarray:
    """The cuboid with new half-extents (each at least :data:`MIN_SIZE`)."""
    out = np.array(params, dtype=np.float64)
    out[3:6] = np.maximum(_finite(half_extents, 3, "cuboid half-extents"), MIN_SIZE)
    return out


def sphere_centres(params: np.ndarray) -> np.ndarray:
    """The three sphere centres ``(3, 3)`` of a sphere-triangle ``(12,)``."""
    return np.array(params[3:12], dtype=np.float64).reshape(3, 3)


def sphere_triangle_with_centre(params: np.ndarray, k: int, position) -> np.ndarray:
    """The sphere-triangle with sphere ``k``'s centre moved to ``position``."""
    out = np.array(params, dtype=np.float64)
    out[3 + 3 * k : 6 + 3 * k] = _finite(position, 3, f"sphere {k}'s centre")
    return out


def sphere_triangle_with_radius(params: np.ndarray, k: int, radius: float) -> np.ndarray:
    """The sphere-triangle with sphere ``k``'s radius set (at least :data:`MIN_SIZE`)."""
    out = np.array(params, dtype=np.float64)
    out[k] = max(float(_finite([radius], 1, f"sphere {k}'s radius")[0]), MIN_SIZE)
    return out


# --- the state ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Snapshot:
    params: np.ndarray
    existence: np.ndarray
    base: HandleSet
    selected: int | None
    colors: np.ndarray


class EditorState:
    """The handle set being edited, the base it was edited from, the selection and the undo stack.

    ``base`` is the set ``A`` that the current edits ``A'`` started from (the loaded file, or
    the last adopted model result); "adapt rest of shape" optimises from it. Consecutive edits
    with the same key (one slider, one gizmo) within ``coalesce_s`` seconds form one undo step;
    :meth:`end_gesture` closes a step early (a gizmo release). ``colors`` holds each slot's
    palette index (:func:`shapehandles.viz.colors.handle_colors`): it follows a handle when a
    model result replaces the set (:func:`carry_colors`). Methods are thread-safe.
    """

    def __init__(
        self,
        handles: HandleSet,
        output: str | os.PathLike,
        *,
        coalesce_s: float = 1.0,
        max_undo: int = 500,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if handles.type not in EDITABLE_TYPES:
            raise ShapeHandlesError(f"the editor edits {', '.join(EDITABLE_TYPES)} handles, not {handles.type!r}")
        self.handles = _copy(handles)
        self.base = _copy(handles)
        self.output = Path(output)
        self.selected: int | None = None
        self.colors = np.arange(len(handles))
        self._undo: list[_Snapshot] = []
        self._last_key: Hashable | None = None
        self._last_time = -np.inf
        self._coalesce_s = coalesce_s
        self._max_undo = max_undo
        self._clock = clock
        self.lock = threading.RLock()

    # selection ---------------------------------------------------------------------------

    def existing(self) -> list[int]:
        """Indices of the handles that exist (existence > 0.5)."""
        return [int(i) for i in np.flatnonzero(self.handles.existence > EXISTS)]

    def select(self, index: int | None) -> None:
        with self.lock:
            if index is not None and index not in self.existing():
                raise ShapeHandlesError(f"no existing handle {index} (existing: {self.existing()})")
            self.selected = index

    # edits -------------------------------------------------------------------------------

    def _edit(self, key: Hashable, index: int, new_params: np.ndarray) -> None:
        with self.lock:
            self._record(key)
            self.handles.params[index] = new_params

    def _check(self, index: int, type_names: tuple[str, ...]) -> np.ndarray:
        if self.handles.type not in type_names:
            raise ShapeHandlesError(f"this edit needs {' or '.join(type_names)} handles, the set holds {self.handles.type}")
        if not 0 <= index < len(self.handles):
            raise ShapeHandlesError(f"no handle {index} (the set has {len(self.handles)})")
        return self.handles.params[index]

    def set_pose(self, index: int, position, wxyz) -> None:
        """Move and rotate cuboid (or superquadric) ``index`` to a gizmo pose."""
        with self.lock:
            p = self._check(index, BOX_LAYOUT_TYPES)
            self._edit(("pose", index), index, cuboid_with_pose(p, position, wxyz))

    def set_half_extents(self, index: int, half_extents) -> None:
        with self.lock:
            p = self._check(index, BOX_LAYOUT_TYPES)
            self._edit(("size", index), index, cuboid_with_half_extents(p, half_extents))

    def set_exponent(self, index: int, k: int, value: float) -> None:
        """Set superquadric ``index``'s shape exponent ``k`` (0: ``e1``, along local z; 1: ``e2``, in
        the local xy plane), clamped to :data:`EXPONENT_RANGE`."""
        with self.lock:
            p = self._check(index, ("superquadric",))
            if k not in (0, 1):
                raise ShapeHandlesError(f"a superquadric has exponents 0 (e1) and 1 (e2), not {k}")
            out = p.copy()
            out[12 + k] = np.clip(_finite([value], 1, "superquadric exponent")[0], *EXPONENT_RANGE)
            self._edit(("exponent", index, k), index, out)

    def set_centre(self, index: int, k: int, position) -> None:
        """Move sphere ``k`` (0, 1, 2) of sphere-triangle ``index``."""
        with self.lock:
            p = self._check(index, ("sphere_triangle",))
            self._edit(("centre", index, k), index, sphere_triangle_with_centre(p, k, position))

    def set_radius(self, index: int, k: int, radius: float) -> None:
        with self.lock:
            p = self._check(index, ("sphere_triangle",))
            self._edit(("radius", index, k), index, sphere_triangle_with_radius(p, k, radius))

    def remove(self, index: int) -> None:
        """Delete a handle (its existence becomes 0, so the file keeps its slot)."""
        with self.lock:
            if index not in self.existing():
                raise ShapeHandlesError(f"no existing handle {index} to remove")
            self._record(("remove", index), coalesce=False)
            self.handles.existence[index] = 0.0
            if self.selected == index:
                self.selected = None

    def replace(self, handles: HandleSet) -> None:
        """Adopt a whole new set (a model's result) as the current set and the new base; deselects."""
        if handles.type != self.handles.type:
            raise ShapeHandlesError(f"cannot replace {self.handles.type} handles with {handles.type} handles")
        with self.lock:
            self._record(("replace",), coalesce=False)
            new = _copy(handles)
            new.frame, new.meta = self.handles.frame, dict(self.handles.meta)
            self.colors = carry_colors(self.handles, self.colors, new)
            self.handles, self.base = new, _copy(new)
            self.selected = None  # a decoded set's slots do not correspond to the old handles

    def end_gesture(self) -> None:
        """Close the current undo step: the next edit starts a new one."""
        with self.lock:
            self._last_key = None

    # undo and save -----------------------------------------------------------------------

    def _record(self, key: Hashable, coalesce: bool = True) -> None:
        now = self._clock()
        if coalesce and key == self._last_key and now - self._last_time <= self._coalesce_s:
            self._last_time = now
            return
        h = self.handles
        self._undo.append(_Snapshot(h.params.copy(), h.existence.copy(), self.base, self.selected, self.colors.copy()))
        del self._undo[: -self._max_undo]
        self._last_key, self._last_time = (key if coalesce else None), now

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def undo_steps(self) -> int:
        """How many steps :meth:`undo` can take back."""
        return len(self._undo)

    def undo(self) -> bool:
        """Restore the state before the last edit step; ``False`` when there is nothing to undo."""
        with self.lock:
            if not self._undo:
                return False
            s = self._undo.pop()
            self.handles.params, self.handles.existence = s.params, s.existence
            self.base, self.selected, self.colors = s.base, s.selected, s.colors
            self._last_key = None
            return True

    def snapshot(self) -> HandleSet:
        """A copy of the current set (for a model call that runs outside the lock)."""
        with self.lock:
            return _copy(self.handles)

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the current set as a ``shapehandles/1`` file, atomically, to ``path`` or the output."""
        with self.lock:
            hs = _copy(self.handles)
        problem = hs.handle_type.validate(hs.params) if len(hs) else None
        if problem:
            raise ShapeHandlesError(f"cannot save the edited set: {problem}")
        hs.meta = {**hs.meta, "edited": True}
        dest = Path(self.output if path is None else path)
        try:
            return save_handles(hs, dest)
        except OSError as e:
            raise ShapeHandlesError(f"cannot save {dest}: {e.strerror or e}") from None


MATCH_LIMIT = 1_000_000  # old x new handle pairs beyond which colours simply stay with the slots


def carry_colors(old: HandleSet, old_colors: np.ndarray, new: HandleSet) -> np.ndarray:
    """Palette indices for ``new``'s slots such that each handle keeps its colour across a replace.

    A decoded set's slots need not line up with the old set's, so the existing new handles are
    matched one-to-one to the existing old ones by the distance of their bounding boxes
    (minimum total distance); a matched handle takes its partner's colour, and the others take
    the smallest palette indices left over, in slot order.
    """
    from scipy.optimize import linear_sum_assignment

    from shapehandles.eval.occupancy import BOUNDS

    colors = np.full(len(new), -1)
    old_ex, new_ex = np.flatnonzero(old.existence > EXISTS), np.flatnonzero(new.existence > EXISTS)
    if len(old_ex) and len(new_ex) and len(old_ex) * len(new_ex) <= MATCH_LIMIT:
        a = BOUNDS[old.type](old.params[old_ex]).reshape(len(old_ex), 6)
        b = BOUNDS[new.type](new.params[new_ex]).reshape(len(new_ex), 6)
        rows, cols = linear_sum_assignment(np.abs(a[:, None, :] - b[None, :, :]).sum(-1))
        colors[new_ex[cols]] = old_colors[old_ex[rows]]
    free = np.setdiff1d(np.arange(len(new) + len(old_colors)), colors)
    colors[colors < 0] = free[: int((colors < 0).sum())]
    return colors


def _copy(hs: HandleSet) -> HandleSet:
    return HandleSet(hs.type, hs.params.copy(), hs.existence.copy(), hs.frame, dict(hs.meta))
