"""Handle types behind one interface, and their registry: the one place that knows each type.

A handle type plugs in by giving its parameter count and names, the map from raw network
outputs (tanh range) to valid parameters, its similarity distance field, its signed distance
and inside test, a triangle mesh (for export, rendering and surface sampling) and a
validator for parameters read from files. Optional parts: how its parameters move under
``x -> a R x + b`` (augmentation, re-framing), axis-aligned bounds and cheap pre-tests (fast
occupancy), its meshes' bounds and volume without meshes (``info``), the editor's layout
(:mod:`shapehandles.edit_layout`), its numba field and its free variables (direct
optimisation: ``fit``, ``parse --refine``). Callers ask the type, never its name;
a type without an optional part gets a slower path or one clear error. Register a new one
with :func:`register`.

Nothing here imports torch: the kernels import it only when given tensors, and the parts that
reading, validating, describing and meshing handle files need (``info``, ``export``) run on
numpy arrays (:mod:`shapehandles.kernels.xp`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from shapehandles.edit_layout import BoxEdit, EditLayout, Scalar, SpheresEdit
from shapehandles.icosphere import icosphere
from shapehandles.kernels import cuboid as _cuboid
from shapehandles.kernels import sphere_triangle as _st
from shapehandles.kernels import superquadric as _sq
from shapehandles.kernels.rotation import rotation_6d_to_matrix

if TYPE_CHECKING:
    import torch

TensorFn = Callable[["torch.Tensor", "torch.Tensor"], "torch.Tensor"]
Mapper = Callable[[Callable[[np.ndarray], float], np.ndarray], list[float]]  # (fn, rows) -> [fn(row) ...]


@dataclass(frozen=True)
class HandleType:
    """Everything the rest of the library needs to know about one kind of handle.

    Tensor functions take ``points (..., P, 3)`` and ``params (..., D)`` (see
    :mod:`shapehandles.kernels`); ``inside`` also takes numpy arrays. ``mesh``, ``validate``,
    ``bounds``, ``measure`` and ``screen`` work on numpy parameters, ``transform`` on both.
    """

    name: str
    num_params: int
    param_names: tuple[str, ...]
    from_raw: Callable[["torch.Tensor"], "torch.Tensor"]  # tanh range -> params; numpy too for torch-free parsing (else given a tensor)
    to_raw: Callable[["torch.Tensor"], "torch.Tensor"]
    distance: TensorFn  # the similarity's distance field (paper Sec. 3.1)
    signed_distance: TensorFn  # to the handle's full volume, negative inside
    inside: TensorFn
    mesh: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # (D,) -> vertices (V, 3), faces (F, 3)
    validate: Callable[[np.ndarray], str | None]  # (K, D) -> problem description or None
    fused_field: str | None = None  # the numba field in shapehandles.fused matching ``distance``, if any
    # (params (..., D), R (3, 3), a, b (3,)) -> the handles' params under x -> a R x + b (a > 0)
    transform: Callable[[Any, Any, float, Any], Any] | None = None
    # (K, D) -> (K, 2, 3) boxes (lo, hi) holding each handle's volume; none: tested at every point
    bounds: Callable[[np.ndarray], np.ndarray] | None = None
    # (K, D), map -> the meshes' bounds lo (3,), hi (3,) and summed volume, without building meshes
    measure: Callable[[np.ndarray, Mapper], tuple[np.ndarray, np.ndarray, float]] | None = None
    # (points (M, 3) float64, params (D,)) -> (surely_inside, undecided): exact cheap implications
    screen: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
    fast_inside: TensorFn | None = None  # ``inside`` for (P, 3), (D,) without gradients, faster, equal
    editor: EditLayout | None = None  # how the editor edits it; none: not editable
    # (K, D) valid params <-> (K, D) unconstrained variables, for direct optimisation (``fit``,
    # ``parse --refine``); none: the type cannot be optimised directly
    to_free: Callable[["torch.Tensor"], "torch.Tensor"] | None = None
    from_free: Callable[["torch.Tensor"], "torch.Tensor"] | None = None

    def sample_surface(self, params: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
        """``n`` area-weighted points on the surface of one handle ``(D,)``, seeded."""
        v, f = self.mesh(np.asarray(params, dtype=np.float64))
        return sample_triangles(v, f, n, np.random.default_rng(seed))

    def boxes(self, params: np.ndarray) -> np.ndarray:
        """Axis-aligned boxes ``(K, 2, 3)`` around handles ``(K, D)`` for display and matching:
        ``bounds`` where the type has them, else each mesh's vertex bounds."""
        if self.bounds is not None:
            return self.bounds(params)
        vs = [self.mesh(np.asarray(p, dtype=np.float64))[0] for p in params]
        return np.array([[v.min(0), v.max(0)] for v in vs]).reshape(len(params), 2, 3)


_REGISTRY: dict[str, HandleType] = {}


def register(handle_type: HandleType) -> HandleType:
    """Add a handle type to the registry (its ``name`` is what handle files store)."""
    _REGISTRY[handle_type.name] = handle_type
    return handle_type


def get_handle_type(name: str) -> HandleType:
    """Look a handle type up by name, with the list of known ones in the error."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown handle type {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


def unregister(name: str) -> None:
    """Remove a handle type (tests register toy types for a while)."""
    del _REGISTRY[name]


def handle_type_names() -> list[str]:
    return sorted(_REGISTRY)


def layout_transform(points: tuple[int, ...], directions: tuple[int, ...], lengths: slice):
    """A ``transform`` for a layout of 3-vectors: positions start at ``points`` (``x -> a R x + b``),
    directions at ``directions`` (``x -> R x``); ``lengths`` scale by ``a``; the rest stays."""

    def transform(params, R, a: float, b):
        R, b = _like(R, params), _like(b, params)
        out = params.copy() if isinstance(params, np.ndarray) else params.clone()
        for i in points:
            out[..., i : i + 3] = a * (params[..., i : i + 3] @ R.T) + b
        for i in directions:
            out[..., i : i + 3] = params[..., i : i + 3] @ R.T
        out[..., lengths] = a * params[..., lengths]
        return out

    return transform


def _like(x, ref):
    """``x`` as an array of ``ref``'s kind, dtype (and device)."""
    if isinstance(ref, np.ndarray):
        return np.asarray(x, dtype=ref.dtype)
    from shapehandles.kernels.xp import torch

    return torch.as_tensor(x, dtype=ref.dtype, device=ref.device)


MIN_FREE_SIZE = 1e-3  # sizes and radii are optimised as logs, from at least this
FREE_E = (0.1, 1.9)  # a superquadric's optimised exponents stay inside this range


def free_map(logs: slice, exponents: slice | None = None):
    """The ``to_free`` / ``from_free`` fields of a type: the sizes at ``logs`` as logs (always
    positive), the exponents at ``exponents`` through a logistic onto :data:`FREE_E`; the rest as is."""
    lo, hi = FREE_E

    def to_free(params):
        x = params.clone()
        x[:, logs] = params[:, logs].clamp_min(MIN_FREE_SIZE).log()
        if exponents is not None:
            x[:, exponents] = ((params[:, exponents] - lo) / (hi - lo)).clamp(1e-3, 1 - 1e-3).logit()
        return x

    def from_free(x):
        params = x.clone()
        params[:, logs] = x[:, logs].exp()
        if exponents is not None:
            params[:, exponents] = lo + (hi - lo) * x[:, exponents].sigmoid()
        return params

    return {"to_free": to_free, "from_free": from_free}


def mesh_volume(v: np.ndarray, f: np.ndarray) -> float:
    """The volume enclosed by a closed, consistently oriented triangle mesh."""
    t = v[f]
    return float(abs(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()) / 6.0)


def sample_triangles(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Area-weighted uniform samples on a triangle mesh ``(V, 3), (F, 3) -> (n, 3)``."""
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if n == 0 or len(f) == 0:
        return np.zeros((0, 3))
    prob = area / total if total > 0 else np.full(len(f), 1.0 / len(f))
    idx = rng.choice(len(f), size=n, p=prob)
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    t = tri[idx]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])


# --- cuboids ---------------------------------------------------------------------------

_BOX_FACES = np.array(
    [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
     [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]],
    dtype=np.int64,
)  # outward-facing for the corner order of kernels.cuboid.corners


def _cuboid_mesh(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _cuboid.corners(np.asarray(params, dtype=np.float64)), _BOX_FACES.copy()


def _cuboid_bounds(params: np.ndarray) -> np.ndarray:
    """Exact: the box's corners' bounds (a superquadric lies in the box of its first 12 params)."""
    R = rotation_6d_to_matrix(params[:, 6:9], params[:, 9:12])  # columns = box axes
    half = np.abs(R) @ params[:, 3:6, None]  # (K, 3, 1): world half-extent of each box
    c = params[:, 0:3]
    return np.stack([c - half[..., 0], c + half[..., 0]], axis=1)


def _cuboid_measure(params: np.ndarray, map_: Mapper) -> tuple[np.ndarray, np.ndarray, float]:
    """The exact bounds are the meshes' (a box's corners), and a box's volume is ``8 lx ly lz``."""
    box = _cuboid_bounds(params)
    return box[:, 0].min(0), box[:, 1].max(0), float(8.0 * np.prod(params[:, 3:6], axis=1).sum())


_BOX_TRANSFORM = layout_transform(points=(0,), directions=(6, 9), lengths=slice(3, 6))  # exponents stay


def _cuboid_validate(params: np.ndarray) -> str | None:
    bad = np.flatnonzero((params[:, 3:6] < 0).any(axis=1))
    if len(bad):
        return f"handle {bad[0]} has a negative size {params[bad[0], 3:6].tolist()}"
    n1 = np.linalg.norm(params[:, 6:9], axis=1)
    cross = np.linalg.norm(np.cross(params[:, 6:9], params[:, 9:12]), axis=1)
    n2 = np.linalg.norm(params[:, 9:12], axis=1)
    bad = np.flatnonzero((n1 < 1e-9) | (cross < 1e-9 * np.maximum(n1 * n2, 1e-300)))
    if len(bad):
        return f"handle {bad[0]} has a degenerate rotation (r1 zero or parallel to r2)"
    return None


CUBOID = register(
    HandleType(
        name="cuboid",
        num_params=_cuboid.NUM_PARAMS,
        param_names=("cx", "cy", "cz", "lx", "ly", "lz", "r1x", "r1y", "r1z", "r2x", "r2y", "r2z"),
        from_raw=_cuboid.from_raw,
        to_raw=_cuboid.to_raw,
        distance=_cuboid.signed_distance,
        signed_distance=_cuboid.signed_distance,
        inside=_cuboid.inside,
        mesh=_cuboid_mesh,
        validate=_cuboid_validate,
        fused_field="box",
        transform=_BOX_TRANSFORM,
        bounds=_cuboid_bounds,
        measure=_cuboid_measure,
        editor=BoxEdit(),
        **free_map(slice(3, 6)),
    )
)

# --- sphere-triangles ------------------------------------------------------------------


def sphere_triangle_points(params: np.ndarray, subdivisions: int = 2, min_radius: float = 0.0) -> np.ndarray:
    """Points on the three spheres whose convex hull is :func:`sphere_triangle_mesh`."""
    r, c = params[0:3], params[3:12].reshape(3, 3)
    s = icosphere(subdivisions)[0]
    return np.concatenate([c[i] + max(r[i], min_radius) * s for i in range(3)])


def sphere_triangle_mesh(params: np.ndarray, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a sphere-triangle's surface: the convex hull of its three balls."""
    from scipy.spatial import ConvexHull, QhullError

    pts = sphere_triangle_points(params, subdivisions)
    try:
        hull = ConvexHull(pts)
    except QhullError:  # all radii ~0 and collinear centres: a flat sliver; inflate slightly
        pts = sphere_triangle_points(params, subdivisions, min_radius=1e-4)
        hull = ConvexHull(pts)
    used, faces = np.unique(hull.simplices, return_inverse=True)
    faces = faces.reshape(-1, 3)
    v = pts[used]
    # Orient outward: ConvexHull's equations give outward normals per simplex.
    tri = v[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = (nrm * hull.equations[:, :3]).sum(1) < 0
    faces[flip] = faces[flip][:, ::-1]
    return v, faces


def _sphere_triangle_bounds(params: np.ndarray) -> np.ndarray:
    """Exact: the three balls' bounds."""
    r = np.maximum(params[:, 0:3], 0.0)[..., None]
    c = params[:, 3:12].reshape(-1, 3, 3)
    return np.stack([(c - r).min(axis=1), (c + r).max(axis=1)], axis=1)


def _sphere_triangle_volume(p: np.ndarray) -> float:
    """The volume of :func:`sphere_triangle_mesh`, which is its points' convex hull."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(sphere_triangle_points(p)).volume)
    except QhullError:  # a degenerate sliver: the mesh inflates it
        return mesh_volume(*sphere_triangle_mesh(p))


def _sphere_triangle_measure(params: np.ndarray, map_: Mapper) -> tuple[np.ndarray, np.ndarray, float]:
    """The exact bounds are the meshes' (the icosphere's vertices include its poles); qhull
    gives the hull's volume directly, one handle at a time through ``map_``."""
    box = _sphere_triangle_bounds(params)
    return box[:, 0].min(0), box[:, 1].max(0), sum(map_(_sphere_triangle_volume, params))


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    t = np.clip((points - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(points - a - t[:, None] * d, axis=1)


def _sphere_triangle_screen(points: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cheap exact implications for one sphere-triangle: ``(surely_inside, undecided)`` masks.

    Inside one of the three balls implies inside the hull. The hull lies in the centres'
    triangle grown by the largest radius ``R``, so a point farther than ``R`` from the
    centres' plane, or beyond an edge's line (in the plane) by more than ``R``, is outside.
    For (nearly) collinear centres the hull lies in the capsule of the longest pair, of
    radius ``R`` plus the third centre's distance to it. Only undecided points need the
    exact kernel.
    """
    r, c = np.maximum(params[0:3], 0.0), params[3:12].reshape(3, 3)
    d2 = ((points[:, None, :] - c[None]) ** 2).sum(-1)
    sure = (d2 <= (r * r)[None]).any(axis=1)
    big = r.max() * (1 + 1e-9) + 1e-12
    n = np.cross(c[1] - c[0], c[2] - c[0])
    nn = np.linalg.norm(n)
    scale = max(np.linalg.norm(c[1] - c[0]) * np.linalg.norm(c[2] - c[0]), 1e-300)
    if nn > 1e-6 * scale:  # a proper triangle: slab and edge tests
        nu = n / nn
        far = np.abs((points - c[0]) @ nu) > big
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            m = np.cross(c[j] - c[i], nu)
            m /= np.linalg.norm(m)
            if m @ (c[k] - c[i]) > 0:
                m = -m  # outward from the triangle
            far |= (points - c[i]) @ m > big
    else:
        pairs = ((0, 1, 2), (1, 2, 0), (0, 2, 1))
        i, j, k = max(pairs, key=lambda t: np.linalg.norm(c[t[0]] - c[t[1]]))
        slack = _segment_distance(c[k][None], c[i], c[j])[0]
        far = _segment_distance(points, c[i], c[j]) > big + slack * (1 + 1e-9) + 1e-12
    return sure, ~sure & ~far


def _sphere_triangle_validate(params: np.ndarray) -> str | None:
    bad = np.flatnonzero((params[:, 0:3] < 0).any(axis=1))
    if len(bad):
        return f"handle {bad[0]} has a negative radius {params[bad[0], 0:3].tolist()}"
    return None


SPHERE_TRIANGLE = register(
    HandleType(
        name="sphere_triangle",
        num_params=_st.NUM_PARAMS,
        param_names=("r1", "r2", "r3", "c1x", "c1y", "c1z", "c2x", "c2y", "c2z", "c3x", "c3y", "c3z"),
        from_raw=_st.from_raw,
        to_raw=_st.to_raw,
        distance=_st.sphere_distance,
        signed_distance=_st.signed_distance,
        inside=_st.inside,
        mesh=sphere_triangle_mesh,
        validate=_sphere_triangle_validate,
        fused_field="spheres",
        transform=layout_transform(points=(3, 6, 9), directions=(), lengths=slice(0, 3)),
        bounds=_sphere_triangle_bounds,
        measure=_sphere_triangle_measure,
        screen=_sphere_triangle_screen,
        fast_inside=_st.inside_fast,
        editor=SpheresEdit(radii=0, centres=3, count=3),
        **free_map(slice(0, 3)),
    )
)

# --- superquadrics ---------------------------------------------------------------------


def _sgnpow(t: np.ndarray, e: float) -> np.ndarray:
    """``sign(t) |t|^e``, with the cos/sin round-off at the grid's right angles snapped to 0 first."""
    t = np.where(np.abs(t) < 1e-12, 0.0, t)
    return np.sign(t) * np.abs(t) ** e


@lru_cache(maxsize=4)
def _lat_lon_faces(n_lat: int, n_lon: int) -> np.ndarray:
    """Outward triangles of a latitude-longitude grid: south pole 0, ``n_lat - 1`` rings of
    ``n_lon`` vertices (south to north, counter-clockwise about +z), north pole last."""
    j = np.arange(n_lon)
    jn = (j + 1) % n_lon
    last = 1 + (n_lat - 2) * n_lon  # first vertex of the northernmost ring
    rows = [np.stack([np.zeros_like(j), 1 + jn, 1 + j], axis=1)]
    for start in range(1, last, n_lon):
        a, b = start + j, start + jn
        rows += [np.stack([a, b, b + n_lon], axis=1), np.stack([a, b + n_lon, a + n_lon], axis=1)]
    rows.append(np.stack([np.full_like(j, last + n_lon), last + j, last + jn], axis=1))
    return np.concatenate(rows).astype(np.int64)


def superquadric_mesh(params: np.ndarray, n_lat: int = 24, n_lon: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Watertight, outward mesh of a superquadric from its parametric form on a latitude-longitude grid.

    ``l * (cos eta^e1 cos omega^e2, cos eta^e1 sin omega^e2, sin eta^e1)`` (signed powers) with
    single pole vertices, then placed by the centre and rotation as a cuboid's local frame.
    """
    l, e1, e2 = params[3:6], params[12], params[13]
    eta = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1, None]  # the rings, poles apart
    omega = np.linspace(-np.pi, np.pi, n_lon, endpoint=False)[None, :]
    ce, se = _sgnpow(np.cos(eta), e1), _sgnpow(np.sin(eta), e1)
    co, so = _sgnpow(np.cos(omega), e2), _sgnpow(np.sin(omega), e2)
    rings = np.stack([ce * co, ce * so, np.broadcast_to(se, (n_lat - 1, n_lon))], axis=-1).reshape(-1, 3)
    local = np.concatenate([[[0.0, 0.0, -1.0]], rings, [[0.0, 0.0, 1.0]]]) * l
    _, _, R = _cuboid.split(params[:12])
    return params[0:3] + local @ R.T, _lat_lon_faces(n_lat, n_lon).copy()


def _superquadric_validate(params: np.ndarray) -> str | None:
    problem = _cuboid_validate(params[:, :12])  # the first 12 are laid out as a cuboid's
    if problem:
        return problem
    e = params[:, 12:14]
    bad = np.flatnonzero(((e <= 0) | (e > 2)).any(axis=1))
    if len(bad):
        return f"handle {bad[0]} has shape exponents (e1, e2) = {e[bad[0]].tolist()} outside (0, 2]"
    return None


SUPERQUADRIC = register(
    HandleType(
        name="superquadric",
        num_params=_sq.NUM_PARAMS,
        param_names=CUBOID.param_names + ("e1", "e2"),
        from_raw=_sq.from_raw,
        to_raw=_sq.to_raw,
        distance=_sq.signed_distance,
        signed_distance=_sq.signed_distance,
        inside=_sq.inside,
        mesh=superquadric_mesh,
        validate=_superquadric_validate,
        transform=_BOX_TRANSFORM,
        bounds=_cuboid_bounds,
        editor=BoxEdit((Scalar("shape e1 (along z)", 12, 0.1, 2.0), Scalar("shape e2 (in xy)", 13, 0.1, 2.0))),
        **free_map(slice(3, 6), slice(12, 14)),
    )
)
