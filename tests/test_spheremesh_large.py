"""Sphere-meshes of large inputs: vertex clustering to a face budget, the bound measured against
the input surface, chunked sampling, and progress on a terminal.

A 246k-face table (slab top, four legs) stands in for a scan; the Python tests lower the face
budget so that the large-input path runs in seconds, the CLI test uses the default budget.
"""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios

import numpy as np
import pytest
import trimesh

from shapehandles.data.spheremesh import compute_sphere_mesh
from shapehandles.data.spheremesh.large import FACE_BUDGET, cluster_vertices, sample_faces
from shapehandles.data.spheremesh.pipeline import _prepare


def canonical(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(0) + v.max(0))
    return v / np.linalg.norm(v, axis=1).max(), np.asarray(mesh.faces, dtype=np.int64)


def fine_box(extents, at, subdivisions: int) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    for _ in range(subdivisions):
        m = m.subdivide()
    return m.apply_translation(at)


@pytest.fixture(scope="module")
def table() -> trimesh.Trimesh:
    """245,760 faces: a 0.04-thick top and four 0.06-wide legs, each box subdivided 6 times."""
    top = fine_box((1.0, 0.04, 0.6), (0, 0.5, 0), 6)
    legs = [fine_box((0.06, 0.5, 0.06), (x, 0.23, z), 6) for x in (-0.45, 0.45) for z in (-0.25, 0.25)]
    return trimesh.util.concatenate([top, *legs])


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f]
    return float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0)


@pytest.mark.parametrize("budget", [4000, 20000])
def test_clustering_meets_the_budget_and_keeps_the_shape(table, budget):
    v, f = canonical(table)
    cv, cf = cluster_vertices(v, f, budget)
    assert 0.5 * budget <= len(cf) <= budget
    assert len(np.unique(np.sort(cf, axis=1), axis=0)) == len(cf)  # no face twice
    cv, cf = _prepare(cv, cf)
    assert signed_volume(cv, cf) == pytest.approx(signed_volume(v, f), rel=0.1)  # same orientation, same solid
    from scipy.spatial import cKDTree

    assert cKDTree(v).query(cv)[0].max() < 0.05  # every cluster sits on the input surface


def test_clustering_keeps_both_sides_of_a_wall_thinner_than_a_cell():
    v, f = canonical(fine_box((1.0, 0.01, 1.0), (0, 0, 0), 6))  # 49k faces, cells ~8x the thickness
    half = v[:, 1].max()
    cv, cf = cluster_vertices(v, f, 5000)
    assert cv[:, 1].min() == pytest.approx(-half, rel=0.05) and cv[:, 1].max() == pytest.approx(half, rel=0.05)
    res = compute_sphere_mesh(v, f, face_budget=5000)
    assert res.decimated_faces <= 5000 and res.met_bound
    assert res.spheres[:, 3].max() == pytest.approx(half, rel=0.6)  # the thickness bound still sees the wall


def test_large_input_is_decimated_from_its_clustered_copy_and_meets_the_bound(table):
    v, f = canonical(table)
    half_thickest = 0.03 / np.linalg.norm(table.vertices - 0.5 * (table.bounds[0] + table.bounds[1]), axis=1).max()
    res = compute_sphere_mesh(v, f, face_budget=20_000)
    assert 10_000 <= res.decimated_faces <= 20_000
    assert res.met_bound and res.hausdorff < 0.2 and 10 <= res.num_spheres <= 40
    assert np.isfinite(res.spheres).all() and (res.spheres[:, 3] <= 1.05 * half_thickest).all()
    # the reported distance is to the input surface: recompute it from fresh input samples
    from shapehandles.data.spheremesh.surface import SurfaceDistance

    check = SurfaceDistance(sample_faces(v, f, 10_000, np.random.default_rng(7)))
    assert check(res.handles.params, 10_000, seed=7)[0] < 0.2


def test_small_inputs_are_not_clustered():
    v, f = canonical(fine_box((1.0, 0.6, 0.3), (0, 0, 0), 2))
    res = compute_sphere_mesh(v, f, min_spheres=2, max_spheres=8, samples=4000)
    assert res.decimated_faces == len(f) < FACE_BUDGET


def test_chunked_sampling_is_area_weighted_and_on_the_surface(rng):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 0, 1], [0, 2, 1.0]])
    f = np.array([[0, 1, 2], [3, 4, 5]])  # areas 0.5 and 3: a 1 : 6 split
    pts = sample_faces(v, f, 70_000, rng)
    on_top = pts[:, 2] == 1.0
    assert on_top.mean() == pytest.approx(6 / 7, abs=0.005)
    bottom, top = pts[~on_top], pts[on_top]
    assert (bottom[:, 2] == 0).all() and (bottom[:, :2].sum(1) <= 1 + 1e-12).all() and (bottom >= -1e-12).all()
    assert (top[:, 0] / 3 + top[:, 1] / 2 <= 1 + 1e-12).all() and (top >= -1e-12).all()


def test_cli_on_a_large_mesh_shows_its_stages_on_a_terminal(table, tmp_path):
    src = tmp_path / "table.ply"
    table.export(src)
    out = tmp_path / "table.json"
    # stderr on a pseudo-terminal of 24 x 100 characters, as in an interactive shell
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "shapehandles.cli.main", "spheremesh", str(src), "-o", str(out)],
        stdout=subprocess.PIPE, stderr=slave, text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the terminal closed with the process
            break
        if not data:
            break
        chunks.append(data)
    stdout = proc.communicate(timeout=300)[0]
    os.close(master)
    terminal = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, terminal
    for stage in ("load", "repair", f"simplify: 245,760 faces to at most {FACE_BUDGET:,}", "decimate", "Hausdorff"):
        assert stage in terminal, terminal
    assert "wrote" in stdout and "meets 0.2" in stdout
