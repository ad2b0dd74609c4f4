"""The adaptive search's shortcuts give the same sphere-meshes as the plain computations.

Certified misses (:meth:`SurfaceDistance.below`) are true lower bounds and an accepted count gets
exactly the plain two-sided distances; the numba quadric scatter and the vertex renumbering
reproduce the numpy formulations bit for bit (any rounding change can reorder the greedy collapses).
"""

from __future__ import annotations

import numpy as np
import trimesh

from shapehandles.data.spheremesh import handle_params
from shapehandles.data.spheremesh.decimate import Replay
from shapehandles.data.spheremesh.pipeline import _mesh_edges, _prepare, decimate_mesh
from shapehandles.data.spheremesh.sqem import face_planes, vertex_quadrics
from shapehandles.data.spheremesh.surface import SurfaceDistance, union_sdf
from shapehandles.handles import sample_triangles


def little_table() -> tuple[np.ndarray, np.ndarray]:
    """A top on four thin legs: few spheres miss the legs by far, more spheres meet 0.1."""
    top = trimesh.creation.box([1.0, 0.6, 0.05]).apply_translation([0, 0, 0.4])
    legs = [trimesh.creation.cylinder(0.04, 0.8).apply_translation([x, y, 0]) for x in (-0.45, 0.45) for y in (-0.25, 0.25)]
    m = trimesh.util.concatenate([top, *legs])
    v = np.asarray(m.vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(0) + v.max(0))
    return v / np.linalg.norm(v, axis=1).max(), np.asarray(m.faces, dtype=np.int64)


def test_certified_misses_are_lower_bounds_and_passes_are_exact():
    v, f = _prepare(*little_table())
    replay = Replay(decimate_mesh(v, f, 2), 2, 20)
    pts = sample_triangles(v, f, 3000, np.random.default_rng(0))
    fast, plain = SurfaceDistance(pts), SurfaceDistance(pts)
    misses = passes = 0
    for count in replay.counts():
        params = handle_params(*replay.state(count))
        h, mean = fast.below(params, 3000, 0, 0.1)
        exact = plain(params, 3000, 0)
        if mean is None:
            misses += 1
            assert 0.1 <= h <= exact[0], count
        else:
            passes += h < 0.1
            assert (h, mean) == exact, count
    assert misses >= 3 and passes >= 3


def sphere_points(radius: float, n: int, seed: int) -> np.ndarray:
    u = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * u / np.linalg.norm(u, axis=1, keepdims=True)


def ball(*spheres: tuple[float, float, float, float]) -> np.ndarray:
    """Sphere-triangle handles that are single balls ``(x, y, z, r)``."""
    s = np.array(spheres, dtype=np.float64)
    return np.concatenate([np.repeat(s[:, 3:], 3, axis=1), np.tile(s[:, :3], 3)], axis=1)


def test_misses_inside_the_union_or_off_the_mesh_are_certified_from_the_samples():
    """Where the signed distance proves nothing, the samples do: a mesh part deep inside a ball
    (the witnesses, after one full miss) and a ball far from the mesh (the cut-off query)."""
    mesh = np.concatenate([sphere_points(1.0, 1500, 0), sphere_points(0.1, 300, 1)])  # a shell and a core
    one = ball((0, 0, 0, 1.0))
    assert union_sdf(mesh, one).max() < 0.2  # no mesh sample lies outside the ball
    metric, plain = SurfaceDistance(mesh), SurfaceDistance(mesh)
    exact = plain(one, 2000, 0)
    assert metric.below(one, 2000, 0, 0.2) == exact and exact[0] > 0.8  # the core is far: a full miss
    h, mean = metric.below(one, 2000, 0, 0.2)  # now the core's samples are the witnesses
    assert mean is None and 0.2 <= h <= exact[0]
    shell = SurfaceDistance(mesh[:1500])
    two = ball((0, 0, 0, 1.0), (3.0, 0, 0, 0.2))
    assert union_sdf(mesh[:1500], two).max() < 0.2
    h, mean = shell.below(two, 2000, 0, 0.2)
    assert mean is None and 0.2 <= h <= SurfaceDistance(mesh[:1500])(two, 2000, 0)[0]


def test_vertex_quadrics_equal_one_bincount_per_corner_bit_for_bit():
    v, f = _prepare(*little_table())
    n, area = face_planes(v, f)
    w = area / 3.0
    n4 = np.concatenate([n, np.ones((len(n), 1))], axis=1)
    d = np.einsum("ij,ij->i", n, v[f[:, 0]])
    fa = (w[:, None, None] * n4[:, :, None] * n4[:, None, :]).reshape(-1, 16)
    A, b, c = np.zeros((len(v), 16)), np.zeros((len(v), 4)), np.zeros(len(v))
    for k in range(3):
        A += np.stack([np.bincount(f[:, k], fa[:, j], len(v)) for j in range(16)], axis=1)
        b += np.stack([np.bincount(f[:, k], (w * d) * n4[:, j], len(v)) for j in range(4)], axis=1)
        c += np.bincount(f[:, k], w * d * d, len(v))
    got = vertex_quadrics(v, f)
    assert np.array_equal(got[0].reshape(-1, 16), A) and np.array_equal(got[1], b) and np.array_equal(got[2], c)


def test_prepare_drops_unused_vertices_keeping_their_order_and_edges_are_unique_sorted():
    v, f = little_table()
    spare = np.full((3, 3), 5.0)
    v2 = np.concatenate([spare[:1], v[:10], spare[1:], v[10:]])  # unused vertices at 0, 11 and 12
    f2 = np.where(f < 10, f + 1, f + 3)
    pv, pf = _prepare(v2, f2)
    ev, ef = _prepare(v, f)
    assert np.array_equal(pv, ev) and np.array_equal(pf, ef)
    e = _mesh_edges(ef)
    keys = e[:, 0] * len(ev) + e[:, 1]
    assert (e[:, 0] < e[:, 1]).all() and (np.diff(keys) > 0).all()
    assert len(e) == len({tuple(sorted(p)) for t in ef for p in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))})
