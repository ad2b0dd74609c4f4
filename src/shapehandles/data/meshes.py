"""Mesh loading, the canonical frame and surface sampling.

:func:`load_mesh` reads OBJ and OFF itself (numpy for plain triangle files, else line by line) and
PLY, STL, GLB/GLTF with trimesh (no processing), so face order - which per-face segmentations
index - is kept, and parsing an OBJ or OFF never imports trimesh and SciPy (about 1.2 s of CPU);
it checks the mesh, drops unreferenced
vertices and maps it into the canonical frame of ``shared/docs/protocol.md``: bounding-box
centre at the origin, farthest vertex at distance 1, +Y up. ``Mesh.frame`` maps back to the file's
coordinates (``x_source = scale * R x + center``). Non-watertight meshes are fine.

The input's up axis (``up``, one of :data:`shapehandles.up_axis.UP_CHOICES`, default ``y``) is turned
to +Y by the proper axis rotation :func:`up_rotation` (the frame's ``R`` is its transpose); ``auto``
asks the estimator of :mod:`shapehandles.orient` for it, from surface points. OBJ and OFF
files with polygons are read by :mod:`shapehandles.data.polygons`, and ``Mesh.face_map`` says
which of the file's faces each triangle comes from.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapehandles.data.polygons import FaceMap, fan_triangulate, read_obj_polygons, read_off_polygons
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame
from shapehandles.handles import sample_triangles
from shapehandles.up_axis import UP_CHOICES, UP_ROWS

MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")
AREA_EPS = 1e-14  # relative to the squared bounding-box diagonal: a face below it is degenerate


@dataclass
class Mesh:
    """A triangle mesh in the canonical frame; ``frame`` maps it back to ``source``'s coordinates."""

    vertices: np.ndarray  # (V, 3) float64, canonical frame
    faces: np.ndarray  # (F, 3) int64, same order as in the file
    frame: Frame = field(default_factory=Frame)
    source: Path | None = None
    face_map: FaceMap | None = None  # triangle -> the file's face, when the file has polygons


AUTO_POINTS = 4096  # surface samples --up auto draws (seeded); the estimator keeps what it needs


def up_rotation(up: str, points: np.ndarray | None = None) -> np.ndarray:
    """The proper rotation ``Q`` taking input coordinates whose up axis is ``up`` to +Y up
    (:mod:`shapehandles.up_axis`); for ``auto``, the estimator's choice for the shape's surface ``points``."""
    if up == "auto":
        if points is None:
            raise ShapeHandlesError("--up auto needs the shape's surface points")
        from shapehandles.orient.estimator import estimate_up

        return estimate_up(points).rotation
    if up not in UP_ROWS:
        raise ShapeHandlesError(f"unknown up axis {up!r}; use one of {', '.join(UP_CHOICES)}")
    return np.array(UP_ROWS[up], dtype=np.float64)


def normalise(vertices: np.ndarray) -> tuple[np.ndarray, Frame]:
    """Centre on the bounding-box centre and scale the farthest vertex to distance 1 (+Y stays up).

    Returns the canonical vertices and the :class:`Frame` back to the input coordinates; :func:`turn_up`
    then turns another up axis to +Y (the box centre and the scale do not depend on that rotation).
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        raise ShapeHandlesError("cannot normalise an empty vertex list")
    if not np.all(np.isfinite(v)):
        raise ShapeHandlesError("cannot normalise vertices with NaN or infinite coordinates")
    center = 0.5 * (v.min(0) + v.max(0))
    scale = float(np.linalg.norm(v - center, axis=1).max())
    if not scale > 0:
        raise ShapeHandlesError("cannot normalise a shape whose vertices all coincide")
    return (v - center) / scale, Frame(center, scale)


def turn_up(mesh: Mesh, up: str) -> Mesh:
    """``mesh`` (canonical, loaded as Y-up) with its source's ``up`` axis turned to +Y instead, the
    frame still mapping back to the source; the same vertices as ``load_mesh(path, up)``. ``auto``
    estimates the up axis from seeded surface samples of ``mesh``."""
    if up == "y":
        return mesh
    return turn(mesh, up_rotation(up, sample_surface(mesh.vertices, mesh.faces, AUTO_POINTS) if up == "auto" else None))


def turn(mesh: Mesh, q: np.ndarray) -> Mesh:
    """``mesh`` (canonical) turned by the proper rotation ``q`` about the origin, the frame still
    mapping back to the source."""
    frame = Frame(mesh.frame.center, mesh.frame.scale, mesh.frame.rotation @ q.T)
    return Mesh(mesh.vertices @ q.T, mesh.faces, frame, mesh.source, mesh.face_map)


def turn_front(mesh: Mesh) -> Mesh:
    """An upright ``mesh`` turned about +Y so that its front, as the shipped front estimator
    (:mod:`shapehandles.orient.front`) sees it in seeded surface samples, faces +Z."""
    from shapehandles.orient.front import estimate_front

    return turn(mesh, estimate_front(sample_surface(mesh.vertices, mesh.faces, AUTO_POINTS)).turn)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas ``(F,)``."""
    t = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def largest_relative_area(vertices: np.ndarray, faces: np.ndarray, chunk: int = 1 << 18) -> float:
    """The largest face area over the squared bounding-box diagonal of the vertices the faces use.

    Scale-free, so that a valid mesh passes :data:`AREA_EPS` at any scale (1e-160 or 1e160) and a
    numerically flat one fails it at any scale. Computed on coordinates divided by their largest
    magnitude (no under- or overflow) and ``chunk`` faces at a time (no ``(F, 3, 3)`` temporary).
    """
    used = np.zeros(len(vertices), bool)
    used[faces.reshape(-1)] = True
    magnitude = float(np.abs(vertices[used]).max())
    if not magnitude > 0:
        return 0.0
    w = vertices / magnitude
    u = w[used]
    diag2 = float(np.sum((u.max(0) - u.min(0)) ** 2))
    if not diag2 > 0:
        return 0.0
    largest = 0.0  # of |cross|^2 = (2 area)^2, written out: twice as fast as np.cross
    for s in range(0, len(faces), chunk):
        f = faces[s : s + chunk]
        p = w[f[:, 0]]
        a, b = w[f[:, 1]] - p, w[f[:, 2]] - p
        cross2 = (
            (a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]) ** 2
            + (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]) ** 2
            + (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) ** 2
        )
        largest = max(largest, float(cross2.max()))
    return 0.5 * float(np.sqrt(largest)) / diag2


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` area-weighted uniform samples on the surface, ``(n, 3)`` float32, reproducible per ``seed``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if n > 0 and (len(f) == 0 or not face_areas(v, f).sum() > 0):
        raise ShapeHandlesError("cannot sample the surface of a mesh with no area")
    return sample_triangles(v, f, n, np.random.default_rng(seed)).astype(np.float32)


def check_mesh(vertices: np.ndarray, faces: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a raw triangle mesh and return it as float64 / int64 arrays, or raise one clear line."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if f.ndim != 2 or len(f) == 0 or v.ndim != 2 or len(v) == 0:
        raise ShapeHandlesError(f"{where}: no triangle faces found (empty, a point cloud, or not a mesh)")
    if v.shape[1] != 3:
        raise ShapeHandlesError(f"{where}: vertices have {v.shape[1]} coordinates, expected 3")
    if f.shape[1] != 3:
        raise ShapeHandlesError(f"{where}: faces have {f.shape[1]} corners, expected triangles")
    v = v.astype(np.float64)
    if not np.all(np.isfinite(v)):
        raise ShapeHandlesError(f"{where}: vertices have NaN or infinite coordinates")
    if not np.issubdtype(f.dtype, np.integer):
        raise ShapeHandlesError(f"{where}: face indices are not integers")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ShapeHandlesError(
            f"{where}: faces index vertex {int(f.max() if f.max() >= len(v) else f.min())} "
            f"but there are {len(v)} vertices"
        )
    if not largest_relative_area(v, f) > AREA_EPS:
        raise ShapeHandlesError(f"{where}: every face is degenerate (zero area)")
    return v, f


def compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop vertices no face uses (they would skew the frame); face order is kept.

    A mask and a running count rather than ``np.unique``: no sort, no copies of the faces beyond
    the result (a 3M-face mesh needed 340 MB more with ``np.unique``).
    """
    used = np.zeros(len(vertices), bool)
    used[faces.reshape(-1)] = True
    new_index = np.cumsum(used, dtype=np.int64) - 1
    return vertices[used], new_index[faces]


def _read_off_triangles(data: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """Fast path for the common plain-text triangle OFF (PSB, SHREC): ``None`` for anything
    else (comments, colours, polygons, malformed), which then goes through the polygon reader."""
    tok = data.split(maxsplit=4)
    if len(tok) < 5 or tok[0] != b"OFF" or b"#" in data:
        return None
    try:
        nv, nf = int(tok[1]), int(tok[2])
        if nv < 1 or nf < 1:
            return None
        # the vertex numbers one by one, the faces as one string: parsing integers is ~8x faster
        # than parsing floats, and faces hold most of the numbers
        body = tok[4].split(maxsplit=3 * nv)
        if len(body) != 3 * nv + 1:
            return None
        xyz = np.array(list(map(float, body[: 3 * nv])))
        faces_text = body[-1].decode("ascii")
    except (ValueError, UnicodeDecodeError):
        return None
    try:
        idx = np.fromstring(faces_text, dtype=np.int64, sep=" ")  # ValueError at a non-integer
    except ValueError:  # indices written as floats ("3.0 0.0 1.0 2.0") still read
        try:
            nums = np.fromstring(faces_text, sep=" ")
        except ValueError:
            return None
        if not np.all(nums == np.round(nums)):
            return None
        idx = nums.astype(np.int64)
    if len(idx) != 4 * nf:
        return None
    faces = idx.reshape(nf, 4)
    if not np.all(faces[:, 0] == 3):
        return None
    return xyz.reshape(nv, 3), faces[:, 1:].copy()


_OBJ_INDENTED = re.compile(rb"(?:^|\n)[ \t]+[vf][ \t]")
_OBJ_SLASHED = re.compile(rb"/\S*")


def _read_obj_triangles(data: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """Fast path for the common OBJ of triangles (``v x y z`` lines, or all with the same extra
    numbers such as colours, and ``f a b c`` lines, positive indices, ``a/t/n`` allowed): ``None``
    for anything else (comments inside them, polygons, relative indices, continued or indented
    lines), which the line reader then handles."""
    if b"\\\n" in data or b"\\\r\n" in data or _OBJ_INDENTED.search(data):
        return None
    lines = data.splitlines()
    v = [line[2:] for line in lines if line[:2] in (b"v ", b"v\t")]
    f = [line[2:] for line in lines if line[:2] in (b"f ", b"f\t")]
    if not v or not f:
        return None
    vblob, fblob = b" ".join(v), b" ".join(f)
    per_vertex = len(v[0].split())  # 3, or more with a w or colours: the line reader keeps x y z too
    if (b"#" in vblob or b"#" in fblob or per_vertex < 3 or any(len(q.split()) != per_vertex for q in v)
            or any(len(q.split()) != 3 for q in f)):
        return None
    try:
        xyz = np.fromstring(vblob.decode("ascii"), sep=" ")  # stops at the first non-number
        idx = np.fromstring(_OBJ_SLASHED.sub(b"", fblob).decode("ascii"), dtype=np.int64, sep=" ")
    except (ValueError, UnicodeDecodeError):
        return None
    if len(xyz) != per_vertex * len(v) or len(idx) != 3 * len(f) or idx.min() < 1:
        return None
    return xyz.reshape(-1, per_vertex)[:, :3].copy(), idx.reshape(-1, 3) - 1


def read_polygon_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, FaceMap | None]:
    """Read a mesh file's raw vertices and triangles (source coordinates, file face order), checked,
    and the map from triangles to the file's faces when it has polygons (``None``: one triangle each)."""
    p = Path(path)
    if not p.exists():
        raise ShapeHandlesError(f"mesh file not found: {p}")
    if p.is_dir():
        raise ShapeHandlesError(f"expected a mesh file, got a folder: {p}")
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ShapeHandlesError(f"unknown mesh format {suffix or '(no extension)'!r} for {p}; use one of {', '.join(MESH_SUFFIXES)}")
    data = p.read_bytes() if suffix in (".off", ".obj") else b""
    if suffix == ".off":
        fast = _read_off_triangles(data)
        if fast is not None:
            return (*check_mesh(*fast, str(p)), None)
        polygons = read_off_polygons(data)
        if polygons is not None:
            return _triangulated(*polygons, str(p))
    if suffix == ".obj":
        fast = _read_obj_triangles(data)
        if fast is not None:
            return (*check_mesh(*fast, str(p)), None)
        vertices, polygons = read_obj_polygons(data, str(p))
        if polygons and all(len(q) == 3 for q in polygons):
            return (*check_mesh(vertices, np.array(polygons, dtype=np.int64), str(p)), None)
        return _triangulated(vertices, polygons, str(p))
    import trimesh

    try:
        loaded = trimesh.load(str(p), file_type=suffix[1:], force="mesh", process=False, skip_materials=True)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types on corrupt files
        msg = " ".join(str(e).split())[:160]
        raise ShapeHandlesError(f"cannot read {p} as {suffix[1:].upper()} ({type(e).__name__}: {msg})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise ShapeHandlesError(f"{p} holds no triangle mesh (got {type(loaded).__name__})")
    return (*check_mesh(loaded.vertices, loaded.faces, str(p)), None)


def _triangulated(vertices: np.ndarray, polygons: list[list[int]], where: str) -> tuple[np.ndarray, np.ndarray, FaceMap | None]:
    faces, face_map = fan_triangulate(polygons)
    return (*check_mesh(vertices, faces, where), face_map)


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file's raw vertices and triangles (source coordinates, file face order), checked."""
    v, f, _ = read_polygon_mesh(path)
    return v, f


def load_mesh(path: str | os.PathLike, up: str = "y") -> Mesh:
    """Load and check a mesh file whose up axis is ``up``, and bring it into the canonical frame
    (see module docstring)."""
    v, f, face_map = read_polygon_mesh(path)
    v, f = compact(v, f)
    v, frame = normalise(v)
    return turn_up(Mesh(v, f, frame, Path(path), face_map), up)


def mesh_from_arrays(vertices: np.ndarray, faces: np.ndarray, where: str = "mesh", up: str = "y") -> Mesh:
    """Check in-memory vertices/faces and bring them into the canonical frame, like :func:`load_mesh`."""
    v, f = compact(*check_mesh(vertices, faces, where))
    v, frame = normalise(v)
    return turn_up(Mesh(v, f, frame, None), up)
