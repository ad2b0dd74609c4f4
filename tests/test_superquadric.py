import json

import numpy as np
import pytest
import torch
import trimesh
from conftest import assert_clean_failure, run_cli, tol
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from shapehandles.cli.main import main as cli_main
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, load_handles, save_handles
from shapehandles.handles import SUPERQUADRIC, sample_triangles, superquadric_mesh
from shapehandles.kernels import cuboid
from shapehandles.kernels import superquadric as sq
from shapehandles.kernels.rotation import rotation_6d_to_matrix
from shapehandles.kernels.similarity import probe_grid


def random_superquadrics(n, gen, dtype=torch.float64):
    c = torch.randn(n, 3, generator=gen, dtype=dtype) * 0.3
    l = torch.rand(n, 3, generator=gen, dtype=dtype) * 0.5 + 0.05
    r = torch.randn(n, 6, generator=gen, dtype=dtype)
    e = 0.1 + 1.8 * torch.rand(n, 2, generator=gen, dtype=dtype)
    return torch.cat([c, l, r, e], dim=-1)


def direct_F(points: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The inside-outside function straight from its formula, in float64."""
    c, l, e1, e2 = params[0:3], params[3:6], params[12], params[13]
    R = rotation_6d_to_matrix(torch.tensor(params[6:9]), torch.tensor(params[9:12])).numpy()
    x, y, z = (((points - c) @ R / l) ** 2).T  # q = R^T (p - c)
    return (x ** (1 / e2) + y ** (1 / e2)) ** (e2 / e1) + z ** (1 / e1)


def test_inside_outside_and_inside_match_direct_float64():
    gen = torch.Generator().manual_seed(0)
    for prm in random_superquadrics(8, gen):
        pts = torch.randn(500, 3, generator=gen, dtype=torch.float64) * 0.5
        ref = direct_F(pts.numpy(), prm.numpy())
        F = sq.inside_outside(pts, prm).numpy()
        np.testing.assert_allclose(F, ref, rtol=1e-9)
        clear = np.abs(ref - 1) > 1e-9
        assert np.array_equal(sq.inside(pts, prm).numpy()[clear], (ref <= 1)[clear])
        assert 0 < (ref <= 1).sum() < len(ref)  # both sides are exercised


def test_small_exponents_do_not_overflow_in_float32():
    # At the first point (qx / lx)^(2 / e2) = 100^20 = 1e40: beyond float32 if evaluated directly.
    prm = torch.tensor([0, 0, 0, 0.01, 0.3, 0.5, 1, 0, 0, 0, 1, 0, 0.1, 0.1], dtype=torch.float32)
    pts = torch.tensor([[1.0, 0.9, 0.9], [0.005, 0.1, 0.2], [0.0, 0.0, 0.0]])
    logF = sq.log_inside_outside(sq.to_local(pts, prm), prm)
    ref = np.log(direct_F(pts[:2].double().numpy(), prm.double().numpy()))  # F = 0 at the centre
    assert torch.isfinite(logF).all() and torch.isfinite(sq.signed_distance(pts, prm)).all()
    np.testing.assert_allclose(logF[:2].numpy(), ref, rtol=1e-4)
    assert sq.inside(pts, prm).tolist() == [False, True, True]


def test_signed_distance_exact_for_spheres_and_ellipsoid_axes():
    gen = torch.Generator().manual_seed(1)
    for prm in random_superquadrics(5, gen):
        sphere = prm.clone()
        sphere[3:6], sphere[12:14] = sphere[3], 1.0
        pts = torch.randn(300, 3, generator=gen, dtype=torch.float64) * 0.6
        ref = (pts - sphere[0:3]).norm(dim=-1) - sphere[3]
        torch.testing.assert_close(sq.signed_distance(pts, sphere), ref, atol=tol.f64, rtol=0)
        ellipsoid = prm.clone()
        ellipsoid[12:14] = 1.0
        R = rotation_6d_to_matrix(prm[6:9], prm[9:12])
        s = torch.linspace(0.1, 2.5, 9, dtype=torch.float64)
        for axis in range(3):
            for sign in (-1, 1):
                along = prm[0:3] + sign * (s * prm[3 + axis])[:, None] * R[:, axis]
                d = sq.signed_distance(along, ellipsoid)
                torch.testing.assert_close(d, (s - 1) * prm[3 + axis], atol=tol.f64, rtol=0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_sign_matches_inside(seed):
    gen = torch.Generator().manual_seed(seed)
    prm = random_superquadrics(1, gen)[0]
    pts = torch.randn(400, 3, generator=gen, dtype=torch.float64) * 0.5
    d = sq.signed_distance(pts, prm)
    clear = d.abs() > 1e-9
    assert torch.equal((d <= 0)[clear], sq.inside(pts, prm)[clear])


def test_radial_distance_is_along_the_ray_and_bounds_true_distance():
    """|d| is the distance to the surface point on the ray from the centre, never below the nearest one."""
    gen = torch.Generator().manual_seed(2)
    rng = np.random.default_rng(0)
    for prm in random_superquadrics(5, gen):
        v, f = superquadric_mesh(prm.numpy(), n_lat=96, n_lon=192)
        ray = torch.as_tensor(v) - prm[0:3]
        s = 0.2 + 2 * torch.rand(len(v), 1, generator=gen, dtype=torch.float64)
        d_ray = sq.signed_distance(prm[0:3] + s * ray, prm)
        torch.testing.assert_close(d_ray, (s[:, 0] - 1) * ray.norm(dim=-1), atol=1e-9, rtol=0)
        surface = sample_triangles(v, f, 200_000, rng)
        pts = torch.randn(400, 3, generator=gen, dtype=torch.float64) * 0.5
        true = cKDTree(surface).query(pts.numpy())[0]
        d = sq.signed_distance(pts, prm).abs().numpy()
        assert np.all(d >= true - 0.01), (true - d).max()


def test_box_like_superquadric_approaches_cuboid_distance():
    gen = torch.Generator().manual_seed(3)
    box = torch.tensor([0.1, -0.2, 0.05, 0.5, 0.4, 0.3, 1, 2, 0, -1, 0, 1], dtype=torch.float64)
    prm = sq.from_cuboid(box, e=0.1)
    assert prm.shape == (14,) and torch.equal(prm[:12], box)
    R = rotation_6d_to_matrix(box[6:9], box[9:12])
    pts = []
    for axis in range(3):  # near the face centres, outside and just inside (away from edges)
        s = torch.cat([torch.rand(30, generator=gen) * 0.5 + 1.1, torch.rand(30, generator=gen) * 0.15 + 0.8])
        s = s.double() * torch.where(torch.rand(60, generator=gen) < 0.5, -1.0, 1.0).double()
        q = torch.randn(60, 3, generator=gen, dtype=torch.float64) * 0.02
        q[:, axis] = s * box[3 + axis]
        pts.append(box[0:3] + q @ R.T)
    pts = torch.cat(pts)
    d, ref = sq.signed_distance(pts, prm), cuboid.signed_distance(pts, box)
    assert (d - ref).abs().max() < 0.01, (d - ref).abs().max()


@pytest.mark.parametrize("e", [(1.0, 1.0), (0.1, 0.1), (1.9, 1.9), (0.3, 1.5), (1.2, 0.2)])
def test_mesh_is_on_the_surface_watertight_and_has_the_volume(e):
    gen = torch.Generator().manual_seed(4)
    prm = random_superquadrics(1, gen)[0]
    prm[12:14] = torch.tensor(e, dtype=torch.float64)
    v, f = SUPERQUADRIC.mesh(prm.numpy())
    assert v.dtype == np.float64
    np.testing.assert_allclose(sq.inside_outside(torch.as_tensor(v), prm).numpy(), 1.0, atol=1e-8)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert abs(m.volume / sq.volume(prm).item() - 1) < 0.02


def test_volume_closed_form_limits():
    l = [0.3, 0.5, 0.7]
    sphere = torch.tensor([0, 0, 0, 0.4, 0.4, 0.4, 1, 0, 0, 0, 1, 0, 1, 1], dtype=torch.float64)
    assert abs(sq.volume(sphere).item() - 4 / 3 * np.pi * 0.4**3) < tol.f64
    box = torch.tensor([0, 0, 0, *l, 1, 0, 0, 0, 1, 0, 1e-3, 1e-3], dtype=torch.float64)
    assert abs(sq.volume(box).item() / (8 * np.prod(l)) - 1) < 0.01
    octahedron = box.clone()
    octahedron[12:14] = 2.0
    assert abs(sq.volume(octahedron).item() - 4 / 3 * np.prod(l)) < tol.f64


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradients_finite_at_degenerate_inputs(dtype):
    params = torch.tensor(
        [[0, 0, 0, 0.5, 0.4, 0.3, 1, 0, 0, 0, 1, 0, 0.1, 0.1],  # point exactly at the centre
         [0, 0, 0, 0.5, 0.4, 0.3, 0, 0, 0, 0, 0, 0, 1.9, 1.9],  # zero rotation vectors
         [0, 0, 0, 0.5, 0.4, 0.3, 1, 0, 0, 2, 0, 0, 0.1, 1.9],  # parallel r1, r2
         [0, 0, 0, 0.0, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 1.9, 0.1]],  # zero size
        dtype=dtype, requires_grad=True,
    )
    pts = torch.tensor([[0.0, 0, 0], [0.5, 0, 0], [0.5, 0.4, 0.3], [2.0, -1, 0.5]], dtype=dtype, requires_grad=True)
    d = sq.signed_distance(pts, params[:, None])
    assert torch.isfinite(d).all()
    (d.sum() + sq.volume(params).sum()).backward()
    assert torch.isfinite(params.grad).all() and torch.isfinite(pts.grad).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batched_equals_looped(dtype):
    gen = torch.Generator().manual_seed(5)
    prms = random_superquadrics(12, gen, dtype).reshape(3, 4, 14)
    pts = torch.randn(50, 3, generator=gen, dtype=dtype)
    batched = sq.signed_distance(pts, prms)
    assert batched.shape == (3, 4, 50) and batched.dtype == dtype
    inside = sq.inside(pts, prms)
    for i in range(3):
        for j in range(4):
            torch.testing.assert_close(batched[i, j], sq.signed_distance(pts, prms[i, j]), atol=tol.f32, rtol=0)
            assert torch.equal(inside[i, j], sq.inside(pts, prms[i, j]))


@settings(max_examples=30, deadline=None)
@given(raw=st.lists(st.floats(-1, 1), min_size=14, max_size=14))
def test_from_raw_is_always_valid_and_to_raw_inverts_it(raw):
    raw = torch.tensor(raw, dtype=torch.float64)
    assume(torch.linalg.cross(raw[6:9], raw[9:12]).norm() > 1e-3)  # rotations pass through, as for cuboids
    prm = SUPERQUADRIC.from_raw(raw)
    assert SUPERQUADRIC.validate(prm.numpy()[None]) is None
    assert (prm[3:6] >= 0.01).all() and (prm[12:14] >= 0.1).all() and (prm[12:14] <= 1.9).all()
    back = SUPERQUADRIC.from_raw(SUPERQUADRIC.to_raw(prm))
    pts = torch.randn(20, 3, dtype=torch.float64)
    torch.testing.assert_close(sq.signed_distance(pts, back), sq.signed_distance(pts, prm), atol=1e-9, rtol=0)


def test_validate_names_the_handle_and_the_problem():
    good = [0, 0, 0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0, 0.5, 1.0]
    assert SUPERQUADRIC.validate(np.array([good])) is None
    for change, needle in [({4: -0.1}, "negative size"), ({13: 3.0}, "outside (0, 2]"), ({12: 0.0}, "outside (0, 2]"),
                           ({9: 2.0, 10: 0.0}, "degenerate rotation")]:
        bad = list(good)
        for k, x in change.items():
            bad[k] = x
        problem = SUPERQUADRIC.validate(np.array([good, bad]))
        assert problem is not None and needle in problem and "handle 1" in problem, problem


ROWS = [[0, 0, 0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0, 0.5, 1.0], [0.5, 0, 0, 0.1, 0.2, 0.1, 1, 1, 0, 0, 1, 1, 1.0, 0.2]]


def test_handle_file_round_trip_and_bad_files(tmp_path):
    hs = HandleSet("superquadric", np.array(ROWS), np.array([1.0, 0.3]), meta={"id": "x"})
    back = load_handles(save_handles(hs, tmp_path / "a.json"))
    assert back.type == "superquadric" and np.array_equal(back.params, hs.params)
    assert np.array_equal(back.existence, hs.existence) and back.meta == {"id": "x"}
    for name, row, needle in [("size", ROWS[0][:3] + [0.1, -0.2, 0.1] + ROWS[0][6:], "negative size"),
                              ("exponent", ROWS[0][:13] + [3.0], "outside (0, 2]")]:
        p = tmp_path / f"bad_{name}.json"
        p.write_text(json.dumps({"format": "shapehandles/1", "type": "superquadric", "params": [row]}))
        with pytest.raises(ShapeHandlesError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            load_handles(p)
        proc = run_cli("info", p)
        assert_clean_failure(proc, needle, p.name)
        assert proc.returncode == 2


def test_cli_export_and_info(tmp_path, capsys):
    src = save_handles(HandleSet("superquadric", np.array(ROWS)), tmp_path / "h.json")
    faces = len(SUPERQUADRIC.mesh(np.array(ROWS[0]))[1])
    for ext in ("glb", "obj", "ply"):
        out = tmp_path / f"h.{ext}"
        cli_main(["export", str(src), "-o", str(out)])
        assert len(trimesh.load(out, force="mesh").faces) == 2 * faces
    cli_main(["info", str(src), "--json-output", "--samples", "20000"])
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    expected = sq.volume(torch.tensor(ROWS)).sum().item()
    assert info["type"] == "superquadric" and abs(info["sum_volume"] / expected - 1) < 0.02
    assert 0.5 * expected < info["union_volume"] < 1.1 * expected


def test_editor_moves_and_resizes_superquadrics_as_cuboids():
    from shapehandles.editor.state import EditorState

    s = EditorState(HandleSet("superquadric", np.array(ROWS)), "unused.json")
    quarter_about_y = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    s.set_pose(1, [0.2, 0.3, 0.4], quarter_about_y)
    s.set_half_extents(1, [0.3, 0.2, 0.1])
    p = s.handles.params[1]
    np.testing.assert_allclose(p[:12], [0.2, 0.3, 0.4, 0.3, 0.2, 0.1, 0, 0, -1, 0, 1, 0], atol=1e-12)
    assert p[12:].tolist() == ROWS[1][12:]
    with pytest.raises(ShapeHandlesError, match="sphere_triangle"):
        s.set_radius(0, 0, 0.1)


def test_all_zero_rows_stay_finite():
    """Training batches pad target sets with all-zero rows (masked out): their fields must not be NaN."""
    probes = probe_grid(dtype=torch.float32)
    zero = torch.zeros(2, 14, requires_grad=True)
    d = SUPERQUADRIC.distance(probes, zero)
    assert torch.isfinite(d).all()
    d.sum().backward()
    assert torch.isfinite(zero.grad).all()
