"""Polygon soups: closed rebuild (volume, manifoldness, thin sheets), closed meshes untouched,
sphere-meshes measured against the original, visible-surface samples, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from conftest import assert_clean_failure, run_cli

from shapehandles.data.meshes import load_mesh, mesh_from_arrays, sample_surface
from shapehandles.data.points import shape_points
from shapehandles.data.repair import closed_or_repaired, is_closed_manifold, repair_soup, visible_points
from shapehandles.data.sources.base import Shape
from shapehandles.data.spheremesh import compute_sphere_mesh
from shapehandles.data.spheremesh.surface import SurfaceDistance
from shapehandles.errors import ShapeHandlesError

A_LO, A_HI = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
B_LO, B_HI = np.array([0.5, 0.25, 0.25]), np.array([1.5, 1.25, 1.25])
UNION_VOLUME = 2.0 - 0.5 * 0.75 * 0.75


def box_soup(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box as 12 triangles with three private corners each: no shared vertex at all."""
    box = trimesh.creation.box(bounds=[lo, hi])
    v = np.asarray(box.vertices)[np.asarray(box.faces)].reshape(-1, 3)
    return v, np.arange(len(v)).reshape(-1, 3)


def two_box_soup() -> tuple[np.ndarray, np.ndarray]:
    va, fa = box_soup(A_LO, A_HI)
    vb, fb = box_soup(B_LO, B_HI)
    return np.concatenate([va, vb]), np.concatenate([fa, fb + len(va)])


def inside(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float = 1e-6) -> np.ndarray:
    return np.all((p > lo + margin) & (p < hi - margin), axis=1)


def test_two_box_soup_repairs_to_a_closed_manifold_of_the_unions_volume():
    v, f = two_box_soup()
    assert len(f) == 24 and not is_closed_manifold(f)
    rep = repair_soup(v, f)
    assert is_closed_manifold(rep.faces)
    mesh = trimesh.Trimesh(rep.vertices, rep.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(UNION_VOLUME, rel=0.02)
    assert rep.info["method"] == "winding-number-grid+marching-cubes" and rep.info["input_faces"] == 24


def test_an_open_sheet_becomes_a_thin_closed_shell():
    """A wing given as one open square: it encloses nothing, yet survives as a shell about 2 cells thick."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    rep = repair_soup(v, f)
    assert is_closed_manifold(rep.faces)
    cell = 1.0 / 64
    assert np.abs(rep.vertices[:, 1]).max() < 2 * cell
    assert trimesh.Trimesh(rep.vertices, rep.faces, process=False).volume == pytest.approx(2 * cell, rel=0.25)


def test_a_closed_mesh_is_left_unchanged():
    ico = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    assert is_closed_manifold(f)
    assert closed_or_repaired(v, f) is None
    res = compute_sphere_mesh(v, f, min_spheres=2, max_spheres=4, samples=2000)
    assert "repaired" not in res.handles.meta
    m = mesh_from_arrays(v, f)
    assert np.array_equal(shape_points(Shape(m), 500, 3), sample_surface(m.vertices, m.faces, 500, 3))


def test_sphere_mesh_of_a_soup_is_measured_against_the_original_surface():
    v, f = two_box_soup()
    v = (v - 0.75) / 1.2  # about the canonical frame
    res = compute_sphere_mesh(v, f, min_spheres=4, max_spheres=12, samples=3000, seed=1)
    info = res.handles.meta["repaired"]
    assert info["input_faces"] == 24 and info["faces"] > 24 and res.decimated_faces == info["faces"]
    # the recorded distance is the one to the soup's visible surface (same samples, same seed)
    original = visible_points(v, f, 3000, 1).astype(np.float64)
    h, mean = SurfaceDistance(original)(res.handles.params, 3000, 1)
    assert res.hausdorff == pytest.approx(h) and res.mean_distance == pytest.approx(mean)
    assert res.met_bound


def test_visible_samples_of_the_soup_never_lie_inside_the_other_box():
    v, f = two_box_soup()
    pts = visible_points(v, f, 4000, seed=0)
    assert pts.shape == (4000, 3) and pts.dtype == np.float32
    p = pts.astype(np.float64)
    assert not inside(p, A_LO, A_HI, 1e-4).any() and not inside(p, B_LO, B_HI, 1e-4).any()
    # plain sampling does put about a fifth of its samples there: the test can fail
    plain = sample_surface(v, f, 4000, 0).astype(np.float64)
    assert (inside(plain, A_LO, A_HI, 1e-4) | inside(plain, B_LO, B_HI, 1e-4)).mean() > 0.1


def test_prepare_point_clouds_of_a_soup_are_visible_samples():
    v, f = two_box_soup()
    shape = Shape(mesh_from_arrays(v, f))
    pts = shape_points(shape, 2000, 0).astype(np.float64) * shape.mesh.frame.scale + shape.mesh.frame.center
    assert not inside(pts, A_LO, A_HI, 1e-4).any() and not inside(pts, B_LO, B_HI, 1e-4).any()


@pytest.mark.parametrize(
    "v, f, needle",
    [
        (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2], [1, 2, 0]]), "degenerate"),
        (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], float), np.array([[0, 1, 2]]), "NaN"),
    ],
)
def test_degenerate_input_gives_one_clear_error(v, f, needle):
    for call in (lambda: repair_soup(v, f), lambda: visible_points(v, f, 10), lambda: compute_sphere_mesh(v, f)):
        with pytest.raises(ShapeHandlesError, match=needle):
            call()


def test_a_single_triangle_becomes_a_closed_sliver():
    """One triangle is a (tiny) sheet: it is rebuilt into a closed shell, not an error or a crash."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    rep = repair_soup(v, np.array([[0, 1, 2]]))
    assert is_closed_manifold(rep.faces) and len(rep.faces) > 0


def test_cli_spheremesh_of_a_soup_records_the_repair(tmp_path):
    v, f = two_box_soup()
    soup = tmp_path / "soup.obj"
    soup.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    out = tmp_path / "soup.json"
    proc = run_cli("spheremesh", str(soup), "-o", str(out), "--min-spheres", "4", "--max-spheres", "12")
    assert proc.returncode == 0, proc.stderr
    meta = json.loads(out.read_text())["meta"]
    assert meta["repaired"]["input_faces"] == 24 and meta["met_bound"]
    bad = tmp_path / "flat.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    assert_clean_failure(run_cli("spheremesh", str(bad), "-o", str(tmp_path / "flat.json")), "degenerate")
    assert not (tmp_path / "flat.json").exists()
    assert load_mesh(soup).faces.shape == (24, 3)


def test_parse_reads_a_soup_mesh_as_its_visible_surface(tmp_path):
    """``parse MESH`` samples what a scanner would see: no point on the faces inside the other box."""
    from shapehandles.data.points import read_points

    v, f = two_box_soup()
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "soup.obj")
    pts = read_points(tmp_path / "soup.obj", num_samples=4000, seed=0)
    assert len(pts) == 4000
    assert not (inside(pts, A_LO, A_HI, 1e-3) | inside(pts, B_LO, B_HI, 1e-3)).any()
