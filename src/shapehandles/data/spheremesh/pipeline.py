"""Sphere-mesh supervision for one mesh: decimate once, then pick the sphere count adaptively.

:func:`compute_sphere_mesh` runs the SQEM edge collapse down to ``min_spheres``, replays its
history to every count from ``min_spheres`` up to ``max_spheres`` and keeps the first count whose
two-sided Hausdorff distance to the mesh (``samples`` points on each surface) is below
``hausdorff``; if none is, the ``max_spheres`` state. Inputs above ``face_budget`` faces are
decimated from a vertex-clustered copy (:mod:`.large`); their Hausdorff distance is still
measured against the input surface. Meshes that are not closed (polygon soups) are decimated
from a closed rebuild (:mod:`shapehandles.data.repair`) and measured against their own visible
surface.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from shapehandles.data.meshes import AREA_EPS, largest_relative_area
from shapehandles.data.repair import RESOLUTION, closed_or_repaired, visible_points
from shapehandles.data.spheremesh.large import FACE_BUDGET, cluster_vertices, sample_faces
from shapehandles.data.spheremesh.progress import Progress
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet
from shapehandles.threads import beside

RadiusBound = Literal["thickness", "width", "both", "none"]
BALANCE = 1e-3  # weight of the area x edge-length^2 term added to every collapse cost


@dataclass
class SphereMeshResult:
    """A sphere-mesh: ``spheres (n, 4)`` as ``(x, y, z, r)`` and ``triangles (m, 3)`` into them.

    ``triangles`` rows are sphere-triangles ``(i, j, k)``, sphere-edges ``(i, j, j)`` and isolated
    spheres ``(i, i, i)``; row ``t`` is handle ``t`` of ``handles`` (type ``sphere_triangle``).
    """

    spheres: np.ndarray
    triangles: np.ndarray
    handles: HandleSet
    hausdorff: float
    mean_distance: float
    num_spheres: int
    met_bound: bool
    # Hausdorff of every count tried: exact for the chosen one, a lower bound (>= the bound) for those missed
    curve: dict[int, float] = field(default_factory=dict)
    seconds: float = 0.0
    decimated_faces: int = 0  # faces the SQEM decimation started from (fewer than the input's when clustered)


def handle_params(spheres: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Sphere-triangle parameters ``(m, 12) = r1, r2, r3, c1, c2, c3`` of the rows."""
    s = spheres[rows]  # (m, 3, 4)
    return np.concatenate([s[:, :, 3], s[:, :, :3].reshape(-1, 9)], axis=1)


def check_arrays(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validated float64 vertices and int64 faces, or one clear :class:`ShapeHandlesError`."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ShapeHandlesError(f"sphere-mesh: vertices must be a non-empty (V, 3) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ShapeHandlesError(f"sphere-mesh: faces must be a non-empty (F, 3) array of triangles, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise ShapeHandlesError(f"sphere-mesh: face indices must be integers, got {f.dtype}")
    v = v.astype(np.float64)
    if not np.isfinite(v).all():
        raise ShapeHandlesError("sphere-mesh: vertices contain NaN or infinite coordinates")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ShapeHandlesError(f"sphere-mesh: faces index vertices outside 0..{len(v) - 1}")
    if not largest_relative_area(v, f) > AREA_EPS:  # relative to the mesh's size: any scale works
        raise ShapeHandlesError("sphere-mesh: every face is degenerate (the mesh has no area)")
    return v, f


def _prepare(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices; flip an inward-oriented mesh so that normals point outward."""
    mask = np.bincount(faces.reshape(-1), minlength=len(vertices)) > 0
    new_id = np.cumsum(mask) - 1  # rank among the used vertices, as np.unique would number them
    v, f = vertices[mask], new_id[faces].astype(np.int64)
    t = v[f]
    volume = np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    if volume < 0:
        f = f[:, ::-1].copy()
    return v, f


def _mesh_edges(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    n = int(faces.max()) + 1
    key = np.sort(e[:, 0] * n + e[:, 1])
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    return np.stack([key // n, key % n], axis=1)


def _component_links(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Short vertex pairs ``(L, 2)`` joining the mesh's connected components into one tree."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
    from scipy.spatial import cKDTree

    nv = len(vertices)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(nv, nv))
    ncomp, label = connected_components(graph, directed=False)
    if ncomp == 1:
        return np.zeros((0, 2), np.int64)
    # candidate links: near neighbours in other components, plus every pair of component
    # representatives (so a spanning tree always exists)
    k = min(9, nv)
    dist, nbr = cKDTree(vertices).query(vertices, k=k)
    src = np.repeat(np.arange(nv), k)
    dst, w = nbr.reshape(-1), dist.reshape(-1)
    cross = label[src] != label[dst]
    reps = np.array([np.flatnonzero(label == i)[0] for i in range(ncomp)])
    ri, rj = np.triu_indices(ncomp, 1)
    a = np.concatenate([src[cross], reps[ri]])
    b = np.concatenate([dst[cross], reps[rj]])
    wt = np.concatenate([w[cross], np.linalg.norm(vertices[reps[ri]] - vertices[reps[rj]], axis=1)])
    # MST over components: edges inside a component cost ~0 so they are taken first
    ca, cb = label[a], label[b]
    best: dict[tuple[int, int], tuple[float, int, int]] = {}
    for x, y, d, p, q in zip(ca, cb, wt, a, b):
        key = (min(x, y), max(x, y))
        if key not in best or d < best[key][0]:
            best[key] = (d, p, q)
    keys = list(best)
    rows = np.array([k_[0] for k_ in keys])
    cols = np.array([k_[1] for k_ in keys])
    vals = np.array([best[k_][0] for k_ in keys]) + 1e-12
    tree = minimum_spanning_tree(coo_matrix((vals, (rows, cols)), shape=(ncomp, ncomp))).tocoo()
    links = [best[(min(i, j), max(i, j))][1:] for i, j in zip(tree.row, tree.col)]
    return np.array(links, np.int64).reshape(-1, 2)


def decimate_mesh(
    vertices: np.ndarray, faces: np.ndarray, stop_count: int, radius_bound: RadiusBound = "thickness", balance: float = BALANCE
):
    """Run the collapse loop on a prepared mesh and return its :class:`~.decimate.History`."""
    from shapehandles.data.spheremesh import bounds
    from shapehandles.data.spheremesh.decimate import History, collapse_loop
    from shapehandles.data.spheremesh.sqem import face_planes, vertex_quadrics

    if radius_bound not in bounds.MODES:
        raise ShapeHandlesError(f"sphere-mesh: unknown radius bound {radius_bound!r}; use one of {', '.join(bounds.MODES)}")
    mode = bounds.MODES[radius_bound]
    edges_when_ready = beside(lambda: _mesh_edges(faces))  # overlaps the quadrics and the rays
    normals, areas = face_planes(vertices, faces)
    A, b, c = vertex_quadrics(vertices, faces, (normals, areas))
    nv = len(vertices)
    tau = np.full(nv, np.inf)
    if mode in (2, 3):
        tau = bounds.vertex_thickness(vertices, faces, normals, areas)
    if mode in (1, 3) or (mode == 2 and np.isinf(tau).any()):  # thickness falls back to width where rays miss
        proj = vertices @ bounds.width_directions().T
        wlo, whi = bounds.fan_extents(np.ascontiguousarray(proj), faces)
    else:
        wlo = whi = np.zeros((nv, 0))
    edges = edges_when_ready()
    links = _component_links(vertices, edges)
    all_faces = np.concatenate([faces, np.stack([links[:, 0], links[:, 1], links[:, 1]], axis=1)]).astype(np.int64)
    virtual = np.concatenate([np.zeros(len(faces), bool), np.ones(len(links), bool)])
    all_edges = np.concatenate([edges, np.sort(links, axis=1)]).astype(np.int64)
    children, spheres, costs, stages = collapse_loop(
        vertices, all_faces, virtual, all_edges, A, b, c, tau, wlo, whi, mode, stop_count, balance
    )
    return History(nv, vertices, all_faces, virtual, children, spheres, costs, stages)


def compute_sphere_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    min_spheres: int = 10,
    max_spheres: int = 40,
    hausdorff: float = 0.2,
    samples: int = 10_000,
    seed: int = 0,
    *,
    radius_bound: RadiusBound = "thickness",
    frame: Frame | None = None,
    face_budget: int = FACE_BUDGET,
    progress: Progress | None = None,
    repair_resolution: int = RESOLUTION,
) -> SphereMeshResult:
    """Sphere-mesh of a mesh already in the canonical frame (centred, farthest vertex at 1).

    See the module docstring for the adaptive rule; ``frame`` is stored in the handle set.
    ``progress`` reports the stages (none by default). A mesh that is not closed and manifold
    is first rebuilt by :func:`~shapehandles.data.repair.repair_soup` on a ``repair_resolution``
    grid; that stand-in is decimated, the Hausdorff distance is measured against the input's
    visible surface (:func:`~shapehandles.data.repair.visible_points`) and ``meta["repaired"]``
    says how it was rebuilt.
    """
    from shapehandles.data.spheremesh.decimate import Replay
    from shapehandles.data.spheremesh.surface import SurfaceDistance
    from shapehandles.handles import sample_triangles

    t0 = time.perf_counter()
    if not (1 <= min_spheres <= max_spheres):
        raise ShapeHandlesError(f"sphere-mesh: need 1 <= min_spheres <= max_spheres, got {min_spheres} and {max_spheres}")
    if not hausdorff > 0 or samples < 1:
        raise ShapeHandlesError("sphere-mesh: hausdorff must be > 0 and samples >= 1")
    report = progress or Progress(enabled=False)
    report.stage("repair", "checking and orienting the mesh")
    v, f = check_arrays(vertices, faces)
    rng = np.random.default_rng(seed)
    repair = closed_or_repaired(v, f, repair_resolution)
    src_v, src_f = v, f
    if repair is not None:  # a soup: decimate its closed stand-in, measure against its visible surface
        report.stage("repair", f"{len(f):,} faces not closed: rebuilt on a {repair_resolution}-cell grid")
        v, f = repair.vertices, repair.faces
    clustered = len(f) > face_budget
    if clustered:
        report.stage("simplify", f"{len(f):,} faces to at most {face_budget:,}")
        dv, df = _prepare(*cluster_vertices(v, f, face_budget))
    else:
        dv, df = _prepare(v, f)

    def mesh_samples() -> np.ndarray:
        if repair is not None:
            return visible_points(src_v, src_f, samples, seed).astype(np.float64)
        if clustered:
            return sample_faces(v, f, samples, rng)  # the bound holds against the input surface
        return sample_triangles(dv, df, samples, rng)

    metric_when_ready = beside(lambda: SurfaceDistance(mesh_samples()))  # overlaps the decimation
    report.stage("decimate", f"{len(df):,} faces to {min_spheres} spheres")
    hist = decimate_mesh(dv, df, min_spheres, radius_bound)
    replay = Replay(hist, min_spheres, max_spheres)
    metric = metric_when_ready()
    curve: dict[int, float] = {}
    chosen = None
    for count in replay.counts():
        tried = f"; {count - 1} gave >= {curve[count - 1]:.3f}" if curve else ""
        report.stage("Hausdorff", f"{count} spheres (bound {hausdorff}{tried})")
        spheres, rows = replay.state(count)
        params = handle_params(spheres, rows)
        h, mean = metric.below(params, samples, seed, hausdorff)
        curve[count] = h
        chosen = (count, spheres, rows, params, h, mean)
        if h < hausdorff:
            break
    assert chosen is not None
    count, spheres, rows, params, h, mean = chosen
    if mean is None:  # every count missed: the last one's distances exactly
        h, mean = metric(params, samples, seed)
        curve[count] = h
    met = h < hausdorff
    meta = {
        "method": "sqem-sphere-mesh",
        "num_spheres": int(len(spheres)),
        "hausdorff": h,
        "mean_distance": mean,
        "met_bound": bool(met),
        "radius_bound": radius_bound,
        **({"repaired": repair.info} if repair is not None else {}),
    }
    hs = HandleSet("sphere_triangle", params, frame=frame, meta=meta)
    return SphereMeshResult(
        spheres=spheres,
        triangles=rows,
        handles=hs,
        hausdorff=h,
        mean_distance=mean,
        num_spheres=int(len(spheres)),
        met_bound=bool(met),
        curve=curve,
        seconds=time.perf_counter() - t0,
        decimated_faces=len(df),
    )
