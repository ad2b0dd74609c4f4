"""Occupancy: winding numbers against analytic shapes, fast handle unions against the plain reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from shapehandles.eval.occupancy import PointIndex, handles_occupancy, handles_occupancy_naive, mesh_occupancy
from shapehandles.handle_file import HandleSet
from shapehandles.kernels import sphere_triangle as st

RNG_SEED = 7


def _points(n: int = 20_000, seed: int = 0, extent: float = 1.05) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-extent, extent, (n, 3))


def _random_cuboids(k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-0.6, 0.6, (k, 3)), rng.uniform(0.02, 0.4, (k, 3)), rng.normal(size=(k, 6))], 1)


def _random_sphere_triangles(k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = np.concatenate([rng.uniform(0.0, 0.25, (k, 3)), rng.uniform(-0.8, 0.8, (k, 9))], 1)
    rows[: k // 4, 9:12] = rows[: k // 4, 6:9]  # sphere-edges: a repeated sphere
    rows[k // 4 : k // 3, 0:3] = 0.0  # zero radii: a flat triangle (measure zero)
    c = rows[k // 3 : k // 2, 3:12].reshape(-1, 3, 3)  # (nearly) collinear centres
    c[:, 2] = 0.3 * c[:, 0] + 0.7 * c[:, 1] + rng.normal(0, 1e-8, (len(c), 3))
    rows[k // 3 : k // 2, 3:12] = c.reshape(-1, 9)
    return rows


def _random_superquadrics(k: int, seed: int) -> np.ndarray:
    return np.concatenate([_random_cuboids(k, seed), np.random.default_rng(seed + 100).uniform(0.1, 2.0, (k, 2))], 1)


RANDOM = {"cuboid": _random_cuboids, "sphere_triangle": _random_sphere_triangles, "superquadric": _random_superquadrics}


def test_winding_number_matches_analytic_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.7)  # 20k faces, inscribed: error < 1e-3
    p = _points(30_000)
    occ = mesh_occupancy(sphere.vertices, sphere.faces, p)
    r = np.linalg.norm(p, axis=1)
    clear = np.abs(r - 0.7) > 2e-3
    assert np.array_equal(occ[clear], r[clear] < 0.7)
    assert occ.sum() > 1000


def test_winding_number_matches_analytic_box_and_holes():
    box = trimesh.creation.box(extents=(1.0, 0.6, 0.4))
    p = _points(30_000)
    truth = (np.abs(p) <= np.array([0.5, 0.3, 0.2])).all(1)
    near = (np.abs(np.abs(p) - np.array([0.5, 0.3, 0.2])) < 1e-3).any(1)
    assert np.array_equal(mesh_occupancy(box.vertices, box.faces, p)[~near], truth[~near])
    # Robust to a small hole: drop one of the 12 triangles; points away from it are unchanged.
    holed = mesh_occupancy(box.vertices, box.faces[1:], p)
    far = np.linalg.norm(p - box.triangles_center[0], axis=1) > 0.35
    assert np.array_equal(holed[far & ~near], truth[far & ~near])


def test_inside_out_parts_of_a_soup_are_inside():
    """Soups wind their parts either way (half the INFOMR jets): the inside does not depend on it."""
    a = trimesh.creation.box(extents=(0.8, 0.4, 0.4), transform=trimesh.transformations.translation_matrix((-0.5, 0, 0)))
    b = trimesh.creation.box(extents=(0.4, 0.8, 0.4), transform=trimesh.transformations.translation_matrix((0.5, 0, 0)))
    v = np.concatenate([a.vertices, b.vertices])
    outward = np.concatenate([a.faces, b.faces + len(a.vertices)])
    p = _points(20_000)
    truth = mesh_occupancy(v, outward, p)
    assert truth.sum() > 400  # 2.8 % of the cube
    one_flipped = np.concatenate([a.faces, b.faces[:, ::-1] + len(a.vertices)])
    assert np.array_equal(mesh_occupancy(v, one_flipped, p), truth)
    assert np.array_equal(mesh_occupancy(v, outward[:, ::-1], p), truth)  # all inside out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_sphere_triangle_inside_equals_kernel(seed):
    params = torch.tensor(_random_sphere_triangles(12, seed))
    p = torch.tensor(_points(4000, seed + 10))
    for k in range(len(params)):
        assert torch.equal(st.inside_fast(p, params[k]), st.inside(p, params[k]))


@pytest.mark.parametrize("kind", list(RANDOM))
def test_bounds_contain_every_inside_point(kind):
    params = RANDOM[kind](20, 3)
    hs = HandleSet(kind, params)
    p = _points(20_000, 4)
    box = hs.handle_type.bounds(params)
    inside = hs.handle_type.inside(torch.tensor(p), torch.tensor(params)[:, None, :]).numpy()
    for k in range(len(params)):
        in_box = ((p >= box[k, 0]) & (p <= box[k, 1])).all(1)
        assert not (inside[k] & ~in_box).any()
    assert (inside.sum(1) > 0).sum() >= 12  # most handles hold points: the test cannot pass vacuously


@pytest.mark.parametrize("kind", list(RANDOM))
def test_pruned_union_equals_naive(kind):
    params = RANDOM[kind](30, 5)
    existence = np.random.default_rng(6).uniform(0, 1, len(params))
    hs = HandleSet(kind, params, existence)
    p = _points(20_000, 8)
    fast = handles_occupancy(hs, PointIndex(p))
    ref = handles_occupancy_naive(hs, p)
    assert np.array_equal(fast, ref)
    assert 0 < ref.sum() < len(p)
    # Existence matters: with every handle existing the union grows.
    assert handles_occupancy(HandleSet(kind, params), p).sum() > ref.sum()


def test_owner_excludes_own_handle():
    a = [0, 0, 0, 0.5, 0.5, 0.5, 1, 0, 0, 0, 1, 0]
    b = [2, 0, 0, 0.5, 0.5, 0.5, 1, 0, 0, 0, 1, 0]
    hs = HandleSet("cuboid", [a, b])
    p = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.1, 0, 0]])
    assert handles_occupancy(hs, p).tolist() == [True, True, True]
    assert handles_occupancy(hs, p, owner=np.array([0, 0, 1])).tolist() == [False, True, True]


def test_empty_handle_set_occupies_nothing():
    hs = HandleSet("cuboid", _random_cuboids(3, 0), existence=[0.1, 0.5, 0.2])
    assert not handles_occupancy(hs, _points(1000)).any()


def test_a_ground_truth_computes_its_occupancy_and_samples_once(monkeypatch):
    """A Shape scored against many predictions reuses its occupancy and surface samples: the same
    values as computing them afresh, computed once, and read-only so no caller can change them."""
    import trimesh

    from shapehandles.data.meshes import mesh_from_arrays
    from shapehandles.eval import shapes
    from shapehandles.eval.evaluator import _indices
    from shapehandles.eval.protocol import Protocol

    box = trimesh.creation.box()
    gt = shapes.Shape(Path("box.obj"), mesh=mesh_from_arrays(box.vertices, box.faces))
    vol, _ = _indices(Protocol())
    calls = []
    real = shapes.mesh_occupancy
    monkeypatch.setattr(shapes, "mesh_occupancy", lambda *a: calls.append(1) or real(*a))
    first, again = gt.occupancy(vol), gt.occupancy(vol)
    assert again is first and len(calls) == 1
    np.testing.assert_array_equal(first, real(gt.mesh.vertices, gt.mesh.faces, vol.points))
    s1, s2 = gt.surface(500, 3), gt.surface(500, 3)
    assert s2 is s1 and not np.array_equal(gt.surface(500, 4), s1)
    with pytest.raises(ValueError):
        first[0] = not first[0]
    with pytest.raises(ValueError):
        s1[0, 0] = 5.0
