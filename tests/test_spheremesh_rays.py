"""The numba ray caster of the thickness bound: first hits against brute force and libigl."""

from __future__ import annotations

import igl
import numpy as np
import trimesh

from shapehandles.data.spheremesh.rays import MIDPOINT_DEPTH, RayCaster


def brute_force(v: np.ndarray, f: np.ndarray, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest ``t > 0`` over every triangle (vectorised two-sided Moller-Trumbore)."""
    v0, e1, e2 = v[f[:, 0]], v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    hit, dist = np.full(len(o), -1), np.full(len(o), np.inf)
    for r in range(len(o)):
        p = np.cross(d[r], e2)
        det = np.einsum("ij,ij->i", e1, p)
        with np.errstate(divide="ignore", invalid="ignore"):  # det = 0: parallel, masked below
            s = o[r] - v0
            u = np.einsum("ij,ij->i", s, p) / det
            q = np.cross(s, e1)
            w = q @ d[r] / det
            t = np.einsum("ij,ij->i", e2, q) / det
            ok = (det != 0) & (u >= 0) & (u <= 1) & (w >= 0) & (u + w <= 1) & (t > 0)
        if ok.any():
            hit[r] = np.flatnonzero(ok)[np.argmin(t[ok])]
            dist[r] = t[hit[r]]
    return hit, dist


def scene() -> tuple[np.ndarray, np.ndarray]:
    parts = [
        trimesh.creation.icosphere(subdivisions=3, radius=0.5),
        trimesh.creation.box([0.3, 1.2, 0.1]).apply_translation([0.8, 0, 0]),
        trimesh.creation.cylinder(0.1, 1.0).apply_translation([-0.8, 0.2, 0]),
    ]
    m = trimesh.util.concatenate(parts)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def random_rays(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    o = rng.uniform(-1.2, 1.2, size=(n, 3))
    d = rng.normal(size=(n, 3))
    d[: n // 10, 1:] = 0.0  # axis-aligned rays: zero direction components in the slab test
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_first_hits_match_brute_force(rng):
    v, f = scene()
    o, d = random_rays(rng, 400)
    hit, t = RayCaster(v, f).first_hits(o, d)
    ref_hit, ref_t = brute_force(v, f, o, d)
    assert ((hit < 0) == (ref_hit < 0)).all() and (ref_hit >= 0).sum() > 30
    both = ref_hit >= 0
    assert np.allclose(t[both], ref_t[both], rtol=1e-12, atol=0)  # same t; the face may be the edge neighbour
    assert np.isinf(t[~both]).all() and (hit[~both] == -1).all()


def test_first_hits_agree_with_libigl_up_to_its_float32_rounding(rng):
    v, f = scene()
    o, d = random_rays(rng, 3000)
    hit, t = RayCaster(v, f).first_hits(o, d)
    tree = igl.AABB()
    tree.init(v, f)
    ref_hit, ref_t, _ = tree.intersect_ray_first(v, f, o, d)
    both = (hit >= 0) & (ref_hit >= 0)
    assert ((hit >= 0) != (ref_hit >= 0)).sum() <= 3  # rays grazing an edge, decided by rounding
    assert both.sum() > 300 and np.allclose(t[both], ref_t[both], rtol=1e-6)


def test_stacked_and_lopsided_triangles_build_a_bounded_tree(rng):
    """Identical triangles (no spatial split) and triangles at x = 2^-k (every midpoint split peels
    off one) both fall back to halving by count, so the stacks never overflow."""
    tri = np.array([[0.0, -1, -1], [0, 1, -1], [0, 0, 1]])
    stacked = np.tile(tri, (500, 1))
    lopsided = np.concatenate([tri + [2.0**-k, 0, 0] for k in range(6 * MIDPOINT_DEPTH)])  # deeper than STACK
    for v in (stacked, lopsided):
        f = np.arange(len(v)).reshape(-1, 3)
        o = np.column_stack([np.full(50, -1.0), rng.uniform(-0.3, 0.3, (50, 2))])
        d = np.tile([1.0, 0, 0], (50, 1))
        hit, t = RayCaster(v, f).first_hits(o, d)
        ref_hit, ref_t = brute_force(v, f, o, d)
        assert (hit >= 0).all() and np.allclose(t, ref_t, rtol=1e-12)


def test_a_distance_limit_keeps_only_the_hits_before_it(rng):
    """``tmax``: the first hit if it is nearer than the limit, else a miss, exactly as without one."""
    v, f = scene()
    o, d = random_rays(rng, 2000)
    caster = RayCaster(v, f)
    hit, t = caster.first_hits(o, d)
    tmax = np.where(hit >= 0, t * rng.uniform(0.5, 1.5, len(o)), rng.uniform(0.0, 2.0, len(o)))
    hit_l, t_l = caster.first_hits(o, d, tmax=tmax)
    near = t < tmax
    assert near.sum() > 30 and (~near & (hit >= 0)).sum() > 30
    assert np.array_equal(hit_l[near], hit[near]) and np.array_equal(t_l[near], t[near])
    assert (hit_l[~near] == -1).all() and np.isinf(t_l[~near]).all()


def test_hits_do_not_depend_on_the_thread_count(rng, monkeypatch):
    v, f = scene()
    o, d = random_rays(rng, 6000)
    out = []
    for threads in ("1", "2"):
        monkeypatch.setenv("SHAPEHANDLES_THREADS", threads)
        out.append(RayCaster(v, f).first_hits(o, d))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
