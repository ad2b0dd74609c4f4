"""Sphere-meshes: SQEM algebra, the constrained minimiser against brute force, fallbacks, the
collapse loop on analytic shapes, the union surface kernels, real PSB meshes and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from conftest import assert_clean_failure, data_root, run_cli

from shapehandles.data.spheremesh import compute_sphere_mesh, handle_params
from shapehandles.data.spheremesh.decimate import Replay
from shapehandles.data.spheremesh.export import ply_text
from shapehandles.data.spheremesh.pipeline import _prepare, check_arrays, decimate_mesh
from shapehandles.data.spheremesh.sqem import NO_BOUND, evaluate, minimise, plane_quadric, vertex_quadrics
from shapehandles.data.spheremesh.surface import hull_sdf, sample_sphere_mesh, union_sdf
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.kernels import sphere_triangle as stri


def canonical(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(0) + v.max(0))
    return v / np.linalg.norm(v, axis=1).max(), np.asarray(mesh.faces, dtype=np.int64)


def closed_quadric(v, f):
    A, b, c = vertex_quadrics(v, f)
    return A.sum(0), b.sum(0), float(c.sum())


# --- SQEM algebra and the minimiser ---------------------------------------------------------


def test_plane_quadric_is_the_squared_signed_offset(rng):
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        p, s = rng.normal(size=3), np.append(rng.normal(size=3), rng.random())
        A, b, c = plane_quadric(n, p, weight=2.5)
        assert evaluate(A, b, c, s) == pytest.approx(2.5 * (n @ (s[:3] - p) + s[3]) ** 2, rel=1e-9, abs=1e-12)


def test_vertex_quadrics_sum_area_thirds_of_face_planes():
    v, f = canonical(trimesh.creation.box())
    A, b, c = vertex_quadrics(v, f)
    tm = trimesh.Trimesh(v, f, process=False)
    ref = np.zeros((4, 4))
    for fi in np.flatnonzero((f == 0).any(1)):
        ref += plane_quadric(tm.face_normals[fi], v[f[fi, 0]], tm.area_faces[fi] / 3)[0]
    assert np.allclose(A[0], ref, atol=1e-12)
    assert A[:, 3, 3].sum() == pytest.approx(tm.area)  # total weight = area


@pytest.mark.parametrize("shape", ["sphere", "box", "capsule"])
def test_minimiser_of_a_closed_convex_shape_is_inside_it(shape):
    mesh, inscribed = {
        "sphere": (trimesh.creation.icosphere(subdivisions=3, radius=0.7), 0.69),
        "box": (trimesh.creation.box(extents=(1.0, 0.6, 0.4)), 0.2),
        "capsule": (trimesh.creation.capsule(height=1.0, radius=0.3), 0.3),
    }[shape]
    mesh.apply_translation([0.3, -0.2, 0.1])
    A, b, c = closed_quadric(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    z = np.asarray(mesh.vertices)[:, 2]
    pa, pb = np.asarray(mesh.vertices)[[z.argmin(), z.argmax()]]  # like the last merge of two halves
    for rmax in (NO_BOUND, inscribed):
        s, cost, stage = minimise(A, b, c, pa, pb, rmax)
        assert np.isfinite(s).all() and np.isfinite(cost) and 0 <= s[3] <= rmax
        assert mesh.contains(s[None, :3])[0]
    d = trimesh.proximity.signed_distance(mesh, s[None, :3])[0]  # positive inside
    assert s[3] <= d + 1e-3  # bounded by the inscribed radius, the ball does not poke out
    if shape == "sphere":
        assert np.allclose(s[:3], [0.3, -0.2, 0.1], atol=1e-3) and s[3] == pytest.approx(0.69, abs=0.01)


def brute_box_minimum(A, b, c, pa, pb, rmax, segment: bool):
    """Reference: a dense grid over (lambda, r) on the segment, or scipy's bounded optimiser."""
    if segment:
        lam, r = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, rmax, 401), indexing="ij")
        s = np.concatenate([pa + lam.reshape(-1, 1) * (pb - pa), r.reshape(-1, 1)], axis=1)
        e = np.einsum("ni,ij,nj->n", s, A, s) - 2 * s @ b + c
        return e.min()
    from scipy.optimize import minimize

    best = np.inf
    for x0 in ([0, 0, 0, 0.5 * rmax], np.append(0.5 * (pa + pb), 0.0)):
        res = minimize(
            lambda s: s @ A @ s - 2 * b @ s + c, x0, jac=lambda s: 2 * A @ s - 2 * b,
            bounds=[(None, None)] * 3 + [(0, rmax)], method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12},
        )
        best = min(best, res.fun)
    return best


def test_minimiser_matches_brute_force_on_random_quadrics(rng):
    for trial in range(40):
        k = rng.integers(4, 12)
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        pts = rng.normal(size=(k, 3)) * 0.5
        A, b, c = np.zeros((4, 4)), np.zeros(4), 0.0
        for i in range(k):
            a_, b_, c_ = plane_quadric(n[i], pts[i], rng.random() + 0.1)
            A, b, c = A + a_, b + b_, c + c_
        pa, pb = rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3
        rmax = float(rng.random() * 0.5)
        s, cost, stage = minimise(A, b, c, pa, pb, rmax)
        assert 0 <= s[3] <= rmax + 1e-12 and cost == pytest.approx(evaluate(A, b, c, s))
        if stage <= 1:
            assert cost <= brute_box_minimum(A, b, c, pa, pb, rmax, segment=False) + 1e-7


def test_segment_stage_matches_a_dense_grid(rng):
    # planes of a cylinder around z: A is singular (no information along z), so the segment rules
    for trial in range(10):
        th = rng.random(8) * 2 * np.pi
        A, b, c = np.zeros((4, 4)), np.zeros(4), 0.0
        for t in th:
            n = np.array([np.cos(t), np.sin(t), 0.0])
            a_, b_, c_ = plane_quadric(n, 0.3 * n + [0, 0, rng.normal()])
            A, b, c = A + a_, b + b_, c + c_
        pa, pb = rng.normal(size=3) * 0.2, rng.normal(size=3) * 0.2
        s, cost, stage = minimise(A, b, c, pa, pb, 0.5)
        assert stage == 2
        assert cost <= brute_box_minimum(A, b, c, pa, pb, 0.5, segment=True) + 1e-9


@pytest.mark.parametrize("case", ["zero", "one-plane", "two-parallel", "coincident-ends"])
def test_singular_systems_fall_back_without_nan(case):
    n = np.array([0.0, 0.0, 1.0])
    A, b, c = np.zeros((4, 4)), np.zeros(4), 0.0
    if case in ("one-plane", "coincident-ends"):
        A, b, c = plane_quadric(n, [0, 0, 0.2])
    if case == "two-parallel":
        a1, b1, c1 = plane_quadric(n, [0, 0, 0.2])
        a2, b2, c2 = plane_quadric(-n, [0, 0, -0.2])
        A, b, c = a1 + a2, b1 + b2, c1 + c2
    pa, pb = np.array([0.0, 0.0, 0.2]), np.array([1.0, 0.0, -0.2])
    if case == "coincident-ends":
        pb = pa.copy()
    for rmax in (0.0, 0.3, NO_BOUND):
        s, cost, stage = minimise(A, b, c, pa, pb, rmax)
        assert np.isfinite(s).all() and np.isfinite(cost) and stage >= 2
        assert 0 <= s[3] <= rmax
    s, _, _ = minimise(A, b, c, pa, pb, NO_BOUND)
    if case == "two-parallel":  # the ball between both planes, where the segment crosses the mid-plane
        assert s[3] == pytest.approx(0.2) and s[2] == pytest.approx(0.0, abs=1e-9)


# --- collapse loop and replay ---------------------------------------------------------------


def test_icosphere_decimates_to_one_sphere_of_the_right_radius():
    v, f = canonical(trimesh.creation.icosphere(subdivisions=3))
    res = compute_sphere_mesh(v, f, min_spheres=1, max_spheres=1)
    assert res.num_spheres == 1 and res.triangles.tolist() == [[0, 0, 0]]
    assert np.linalg.norm(res.spheres[0, :3]) < 0.02 and res.spheres[0, 3] == pytest.approx(1.0, abs=0.03)
    assert res.hausdorff < 0.08 and res.met_bound  # 10k samples on 4 pi: ~0.035 apart


def test_capsule_decimates_to_one_sphere_edge():
    v, f = canonical(trimesh.creation.capsule(height=2.0, radius=0.3, count=[24, 24]))
    radius = 0.3 / 1.3  # canonical frame: the capsule's tip is at distance 1
    res = compute_sphere_mesh(v, f, min_spheres=2, max_spheres=2, samples=2000)
    assert res.num_spheres == 2 and len(res.triangles) == 1
    i, j, k = res.triangles[0]
    assert i != j and j == k  # one sphere-edge
    assert np.allclose(res.spheres[:, 3], radius, rtol=0.08)  # the thickness bound estimates r a bit low
    axis = np.abs(res.spheres[:, :3]).argmax(1)
    assert (axis == 2).all() and np.allclose(np.sort(res.spheres[:, 2]), [-1 + radius, 1 - radius], atol=0.05)


def test_box_decimates_to_a_sensible_few():
    v, f = canonical(trimesh.creation.box(extents=(1.0, 0.6, 0.3)).subdivide().subdivide())
    res = compute_sphere_mesh(v, f, min_spheres=1, max_spheres=12, samples=4000)
    half_thin = 0.15 / np.linalg.norm([0.5, 0.3, 0.15])
    assert res.met_bound and 2 <= res.num_spheres <= 8
    assert (res.spheres[:, 3] <= half_thin * 1.02).all()  # never thicker than the slab
    assert (np.abs(res.spheres[:, :3]) <= np.abs(v).max(0) + 1e-9).all()  # centres inside the box


@pytest.mark.parametrize("rule", ["thickness", "both"])  # "width" allows the full width: 2x too wide
def test_long_thin_cylinder_never_yields_a_sphere_wider_than_it(rule):
    mesh = trimesh.creation.cylinder(radius=0.05, height=4.0, sections=24)
    v, f = canonical(mesh.subdivide_to_size(0.2))
    radius = 0.05 / np.linalg.norm([0.05, 2.0])
    hist = decimate_mesh(*_prepare(v, f), stop_count=1, radius_bound=rule)
    nodes = hist.node_spheres()
    assert np.isfinite(nodes).all()
    assert nodes[:, 3].max() <= radius * 1.01


def test_replay_equals_decimating_from_scratch():
    v, f = _prepare(*canonical(trimesh.creation.torus(0.6, 0.2)))
    hist = decimate_mesh(v, f, stop_count=5)
    replay = Replay(hist, 5, 20)
    assert replay.counts() == list(range(5, 21))
    for count in (5, 11, 20):
        direct = Replay(decimate_mesh(v, f, stop_count=count), count, count)
        s1, t1 = replay.state(count)
        s2, t2 = direct.state(count)
        assert np.array_equal(s1, s2) and np.array_equal(t1, t2)


def test_disconnected_parts_still_reach_a_small_count():
    a = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    parts = [a.copy().apply_translation([x, 0, 0]) for x in (-1.0, 0.0, 1.0)]
    v, f = canonical(trimesh.util.concatenate(parts))
    res = compute_sphere_mesh(v, f, min_spheres=1, max_spheres=3, hausdorff=0.1, samples=3000)
    assert res.num_spheres == 3  # one isolated sphere per part: virtual links never become edges
    assert sorted(res.triangles[:, 0] == res.triangles[:, 2]) == [True] * 3


# --- surface kernels ------------------------------------------------------------------------


def test_numba_hull_sdf_matches_the_torch_kernel(rng):
    for _ in range(30):
        prm = np.concatenate([rng.random(3) * 0.3, rng.normal(size=9) * 0.4])
        if rng.random() < 0.3:
            prm[[2, 9, 10, 11]] = prm[[1, 6, 7, 8]]  # a sphere-edge
        pts = rng.normal(size=(200, 3)) * 0.7
        ref = stri.signed_distance(torch.as_tensor(pts), torch.as_tensor(prm)).numpy()
        got = np.array([hull_sdf(p, prm[:3], prm[3:].reshape(3, 3)) for p in pts])
        assert np.allclose(got, ref, atol=1e-9)


def test_sphere_mesh_samples_lie_on_the_union_boundary(rng):
    spheres = np.array([[0, 0, 0, 0.3], [0.8, 0, 0, 0.2], [0, 0.7, 0, 0.25], [0.5, 0.5, 0.3, 0.1]])
    rows = np.array([[0, 1, 2], [1, 2, 3], [0, 3, 3]])
    params = handle_params(spheres, rows)
    pts = sample_sphere_mesh(params, 4000, seed=1)
    assert len(pts) > 2000
    d = union_sdf(pts, params)
    assert d.min() > -0.1 * 0.3 and d.max() < 1e-9  # on or just inside the boundary (inscribed meshes)
    # and they cover it: every union-boundary point of a dense reference is near a sample
    from scipy.spatial import cKDTree

    dense = sample_sphere_mesh(params, 40000, seed=2)
    assert cKDTree(pts).query(dense)[0].max() < 0.08


# --- real meshes, input checks, files -------------------------------------------------------


def psb_meshes(per_category: int):
    root = data_root() / "psb"
    if not root.is_dir():
        pytest.skip(f"PSB data not found at {root} (set SHAPEHANDLES_DATA)")
    out = []
    for cat in ("airplane", "chair", "fourleg", "table"):
        out += sorted((root / cat / "off").glob("*.off"))[:per_category]
    return out


def test_real_psb_meshes_give_valid_sphere_meshes_meeting_the_bound():
    from shapehandles.data.meshes import load_mesh

    for path in psb_meshes(2):
        m = load_mesh(path)
        res = compute_sphere_mesh(m.vertices, m.faces, frame=m.frame)
        assert np.isfinite(res.spheres).all() and (res.spheres[:, 3] >= 0).all(), path
        assert res.triangles.min() >= 0 and res.triangles.max() < res.num_spheres, path
        assert 10 <= res.num_spheres <= 40 and len(res.handles) == len(res.triangles)
        assert np.allclose(res.handles.params, handle_params(res.spheres, res.triangles))
        assert res.met_bound and res.hausdorff < 0.2, (path, res.hausdorff)


def test_one_and_two_threads_give_the_same_sphere_mesh(monkeypatch):
    """The ray casts and signed distances split over threads, and the mesh samples are drawn beside
    the decimation: none of it may change a number (a real PSB mesh, so every path is taken)."""
    from shapehandles.data.meshes import load_mesh

    m = load_mesh(psb_meshes(1)[0])
    out = []
    for threads in ("1", "2"):
        monkeypatch.setenv("SHAPEHANDLES_THREADS", threads)
        out.append(compute_sphere_mesh(m.vertices, m.faces))
    assert np.array_equal(out[0].spheres, out[1].spheres) and np.array_equal(out[0].triangles, out[1].triangles)
    assert out[0].curve == out[1].curve and out[0].mean_distance == out[1].mean_distance


@pytest.mark.parametrize(
    "vertices, faces, needle",
    [
        (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), "nan"),
        (np.zeros((3, 3)) + [[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.array([[0, 1, 3]]), "outside"),
        (np.zeros((3, 2)), np.array([[0, 1, 2]]), "(v, 3)"),
        (np.eye(3), np.array([[0.0, 1.0, 2.0]]), "integers"),
        (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.array([[0, 1, 2]]), "degenerate"),
        (np.eye(3), np.zeros((0, 3), int), "faces"),
    ],
)
def test_malformed_input_fails_with_one_clear_line(vertices, faces, needle):
    with pytest.raises(ShapeHandlesError) as e:
        check_arrays(vertices, faces)
    msg = str(e.value)
    assert "\n" not in msg and needle in msg.lower()


@pytest.mark.parametrize("scale", [1e-170, 1e-12, 1.0, 1e160])
def test_degeneracy_is_judged_relative_to_the_mesh_size(scale):
    from shapehandles.data.meshes import check_mesh

    v, f = canonical(trimesh.creation.icosphere(subdivisions=1))
    d = np.array([0.1, 0.7, 1 / 3])
    flat = np.array([[0, 0, 0], d, 3 * d])  # collinear but for rounding: |cross| = 1.2e-16, not 0
    for check in (check_arrays, lambda v, f: check_mesh(v, f, "mesh")):
        assert check(v * scale, f)[0].shape == v.shape  # a valid mesh passes at any scale
        with pytest.raises(ShapeHandlesError, match="degenerate"):
            check(flat * scale, np.array([[0, 1, 2]]))  # and a flat one fails at any scale


def test_a_tiny_mesh_gives_the_scaled_sphere_mesh(tmp_path):
    from shapehandles.data.meshes import load_mesh

    mesh = trimesh.creation.capsule(height=2.0, radius=0.3, count=[24, 24])
    results = []
    for scale in (1.0, 1e-12):
        path = tmp_path / f"capsule_{scale}.off"  # full precision: 8 fixed decimals would round 1e-12 to 0
        rows = [" ".join(repr(float(x)) for x in p) for p in np.asarray(mesh.vertices) * scale]
        path.write_text(f"OFF\n{len(rows)} {len(mesh.faces)} 0\n" + "\n".join(rows + [f"3 {a} {b} {c}" for a, b, c in mesh.faces]) + "\n")
        m = load_mesh(path)
        results.append((compute_sphere_mesh(m.vertices, m.faces, min_spheres=2, max_spheres=4, samples=2000), m.frame))
    (unit, unit_frame), (tiny, tiny_frame) = results
    assert tiny.met_bound and tiny.num_spheres == unit.num_spheres
    assert np.allclose(tiny.spheres, unit.spheres, atol=1e-9) and tiny.hausdorff == pytest.approx(unit.hausdorff, abs=1e-9)
    assert tiny_frame.scale == pytest.approx(1e-12 * unit_frame.scale, rel=1e-12)


def test_ply_has_radii_and_two_or_three_index_faces():
    spheres = np.array([[0, 0, 0, 0.1], [1, 0, 0, 0.2], [0, 1, 0, 0.3], [5, 5, 5, 0.4]])
    rows = np.array([[0, 1, 2], [1, 2, 2], [3, 3, 3]])
    text = ply_text(spheres, rows)
    lines = text.splitlines()
    assert "property double r" in lines and "element vertex 4" in lines and "element face 2" in lines
    assert lines[-2:] == ["3 0 1 2", "2 1 2"]
    mesh = trimesh.load(trimesh.util.wrap_as_stream(text.encode()), file_type="ply", process=False)
    assert len(mesh.vertices) == 4


def test_cli_writes_handles_with_frame_and_ply(tmp_path):
    mesh = trimesh.creation.capsule(height=2.0, radius=0.3)
    mesh.apply_scale(3.0)
    mesh.apply_translation([10, 0, 0])
    src = tmp_path / "capsule.obj"
    mesh.export(src)
    out, ply = tmp_path / "sm.json", tmp_path / "sm.ply"
    proc = run_cli("spheremesh", src, "-o", out, "--min-spheres", "2", "--max-spheres", "4", "--ply", ply)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # no progress when stderr is no terminal
    hs = load_handles(out)
    assert hs.type == "sphere_triangle" and hs.frame is not None
    assert np.allclose(hs.frame.center, [10, 0, 0], atol=1e-6) and hs.frame.scale == pytest.approx(3.9)
    assert json.loads(out.read_text())["meta"]["met_bound"] is True
    vals = [line.split() for line in ply.read_text().splitlines() if line[:1].isdigit() or line[:1] == "-"]
    centres = np.array([list(map(float, x)) for x in vals if len(x) == 4 and "." in "".join(x)])
    assert np.allclose(centres[:, 0], 10, atol=0.1)  # PLY in source coordinates


def test_cli_bad_input_is_one_line(tmp_path):
    assert_clean_failure(run_cli("spheremesh", tmp_path / "missing.off", "-o", tmp_path / "x.json"), "not found")
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n")
    proc = run_cli("spheremesh", bad, "-o", tmp_path / "x.json")
    assert_clean_failure(proc)
    assert not (tmp_path / "x.json").exists()


def test_zero_radius_handles_still_get_samples_on_their_skeleton():
    params = np.array([[0, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0], [0.2] * 3 + [0, 1, 0] * 3], dtype=float)
    pts = sample_sphere_mesh(params, 2000, seed=0)
    on_segment = (np.abs(pts[:, 1:]).max(1) < 1e-12) & (pts[:, 0] >= 0) & (pts[:, 0] <= 1)
    assert on_segment.sum() >= 16  # the bare segment is geometry too
    assert np.abs(np.linalg.norm(pts[~on_segment] - [0, 1, 0], axis=1) - 0.2).max() < 0.01
