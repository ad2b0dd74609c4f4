"""Mesh loading, the canonical frame and surface sampling (shapehandles.data.meshes)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import tol
from shapehandles.data.meshes import load_mesh, mesh_from_arrays, normalise, sample_surface
from shapehandles.errors import ShapeHandlesError


def _source_box() -> trimesh.Trimesh:
    T = trimesh.transformations.random_rotation_matrix(np.random.default_rng(1).random(3))
    T[:3, 3] = [3.0, -2.0, 5.0]
    return trimesh.creation.box(extents=[4.0, 2.0, 1.0], transform=T)


@pytest.mark.parametrize("ext", ["obj", "off", "ply", "stl", "glb"])
def test_every_format_loads_into_the_canonical_frame(tmp_path, ext):
    box = _source_box()
    path = tmp_path / f"box.{ext}"
    box.export(path)
    m = load_mesh(path)
    assert m.source == path and m.faces.dtype == np.int64 and m.faces.shape[1] == 3
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    np.testing.assert_allclose(0.5 * (lo + hi), 0.0, atol=tol.f64)
    assert np.linalg.norm(m.vertices, axis=1).max() == pytest.approx(1.0, abs=tol.f64)
    # the frame maps back onto the file's coordinates (a box: the 8 corners, any order)
    back = m.frame.to_source(m.vertices)
    d = np.linalg.norm(back[:, None] - box.vertices[None], axis=-1)
    assert d.min(1).max() < 1e-5 and d.min(0).max() < 1e-5


def test_normalise_matches_its_definition():
    v = np.random.default_rng(0).normal(size=(50, 3)) * [3, 1, 0.2] + [10, -4, 2]
    out, frame = normalise(v)
    center = (v.min(0) + v.max(0)) / 2
    scale = np.sqrt(((v - center) ** 2).sum(1)).max()
    np.testing.assert_allclose(frame.center, center)
    assert frame.scale == pytest.approx(scale)
    np.testing.assert_allclose(out, (v - center) / scale)
    np.testing.assert_allclose(frame.to_source(out), v)


def test_face_order_is_kept_and_unused_vertices_dropped(tmp_path):
    p = tmp_path / "t.off"
    p.write_text("OFF\n5 2 0\n9 9 9\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 1 2 3\n3 2 4 3\n")
    m = load_mesh(p)
    assert len(m.vertices) == 4  # the unused (9, 9, 9) would have moved the frame
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_allclose(m.frame.center, [0.5, 0.5, 0.0])


def test_open_meshes_are_normal(tmp_path):
    box = trimesh.creation.box()
    open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    assert not open_box.is_watertight
    open_box.export(tmp_path / "open.obj")
    assert len(load_mesh(tmp_path / "open.obj").faces) == 10


def test_sampling_is_seeded_area_weighted_and_on_the_surface():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2], [3, 0, 2], [0, 2, 2]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])  # areas 0.5 and 3
    a = sample_surface(v, f, 20000, seed=3)
    assert a.dtype == np.float32 and a.shape == (20000, 3)
    np.testing.assert_array_equal(a, sample_surface(v, f, 20000, seed=3))
    assert not np.array_equal(a, sample_surface(v, f, 20000, seed=4))
    upper = a[:, 2] > 1
    assert upper.mean() == pytest.approx(3 / 3.5, abs=0.01)
    lower = a[~upper]
    assert np.all(lower[:, 2] == 0) and np.all(lower[:, 0] + lower[:, 1] <= 1 + 1e-6)
    assert np.all(a[upper, 0] + a[upper, 1] <= 3 + 1e-5)


def _bad_files(d):
    rnd = os.urandom(3000)
    files = {f"random.{e}": rnd for e in ("obj", "off", "ply", "stl", "glb")}
    files.update({
        "text.obj": b"hello\nthis is not a mesh\n",
        "text.off": b"hello\nthis is not a mesh\n",
        "empty.stl": b"",
        "nofaces.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
        "nan.off": b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n",
        "inf.obj": b"v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
        "past.off": b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n",
        "past.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
        "degenerate.obj": b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n",
        "points.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      b"property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
        "mesh.txt": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    })
    for name, data in files.items():
        (d / name).write_bytes(data)



BAD = [
    "random.obj", "random.off", "random.ply", "random.stl", "random.glb", "text.obj", "text.off", "empty.stl",
    "nofaces.obj", "nan.off", "inf.obj", "past.off", "past.obj", "degenerate.obj", "points.ply", "mesh.txt",
    "missing.obj", ".",
]


@pytest.mark.parametrize("name", BAD)
def test_bad_meshes_raise_one_clear_line(tmp_path, name):
    _bad_files(tmp_path)
    path = tmp_path / name
    with pytest.raises(ShapeHandlesError) as e:
        load_mesh(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg


def test_bad_arrays_are_refused():
    with pytest.raises(ShapeHandlesError, match="vertex 7"):
        mesh_from_arrays(np.zeros((3, 3)), np.array([[0, 1, 7]]))
    with pytest.raises(ShapeHandlesError, match="coincide|degenerate"):
        mesh_from_arrays(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(ShapeHandlesError, match="no area"):
        sample_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 5, 0)


POLYGON_OBJ = """# a triangle, a quad, a pentagon (negative indices, v/vt/vn corners), a line (ignored)
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0 0
v 2.5 0.5 0
v 2 1 0
vt 0 0
vn 0 0 1
f 1 2 3
f 2/1/1 5/1/1 7/1/1 3/1/1
f -3 -2 -1 3 2
l 1 4
"""
POLYGON_OFF = """COFF
# the same faces, with colours after them
7 3 0
0 0 0 255 0 0
1 0 0 255 0 0
1 1 0 255 0 0
0 1 0 255 0 0
2 0 0 255 0 0
2.5 0.5 0 255 0 0
2 1 0 255 0 0
3 0 1 2 10 10 10
4 1 4 6 2
5 4 5 6 2 1
"""


@pytest.mark.parametrize("ext, text", [("obj", POLYGON_OBJ), ("off", POLYGON_OFF)])
def test_polygons_are_fan_triangulated_in_file_order(tmp_path, ext, text):
    p = tmp_path / f"poly.{ext}"
    p.write_text(text)
    m = load_mesh(p)
    np.testing.assert_array_equal(m.face_map.source, [0, 1, 1, 2, 2, 2])
    assert m.face_map.count == 3
    back = np.round(m.frame.to_source(m.vertices[m.faces]), 9)  # triangle corners in file coordinates
    expect = [[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[1, 0, 0], [2, 0, 0], [2, 1, 0]], [[1, 0, 0], [2, 1, 0], [1, 1, 0]],
              [[2, 0, 0], [2.5, 0.5, 0], [2, 1, 0]], [[2, 0, 0], [2, 1, 0], [1, 1, 0]], [[2, 0, 0], [1, 1, 0], [1, 0, 0]]]
    np.testing.assert_allclose(back, expect, atol=1e-9)


def test_an_all_quad_obj_keeps_each_quads_triangles_together(tmp_path):
    box = trimesh.creation.box()
    p = tmp_path / "quads.obj"
    quads = ["f 1 2 4 3", "f 5 7 8 6", "f 1 5 6 2", "f 3 4 8 7", "f 1 3 7 5", "f 2 6 8 4"]
    p.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in box.vertices) + "\n".join(quads) + "\n")
    m = load_mesh(p)
    assert m.faces.shape == (12, 3)
    np.testing.assert_array_equal(m.face_map.source, np.repeat(np.arange(6), 2))
    # a triangle file needs no map
    box.export(tmp_path / "tri.obj")
    assert load_mesh(tmp_path / "tri.obj").face_map is None


def _obj_text(v: np.ndarray, f: np.ndarray, style: int) -> str:
    """One OBJ of ``v`` and triangles ``f`` in a writer's style: plain, ``a/t/n`` corners, normals and
    comments between the lines, relative (negative) indices, vertex colours, or indented lines."""
    vl = [f"v {x:.9g} {y:.9g} {z:.9g}" + (" 0.5 0.5 0.5" if style == 4 else "") for x, y, z in v]
    if style == 1:
        fl = [" ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in t) for t in f]
    elif style == 3:
        fl = [" ".join(str(i - len(v)) for i in t) for t in f]
    else:
        fl = [" ".join(str(i + 1) for i in t) for t in f]
    lines = vl + ["vn 0 0 1", "# faces follow", "g part"] * (style == 2) + [("  " if style == 5 else "") + "f " + x for x in fl]
    return "\n".join(lines) + "\n"


@given(seed=st.integers(0, 10_000), style=st.integers(0, 5))
@settings(max_examples=40, deadline=None)
def test_the_numpy_obj_reader_matches_the_line_reader(seed, style):
    """``_read_obj_triangles`` (the fast path) gives exactly what ``read_obj_polygons`` (the line-by-line
    reference) gives, or declines (None) and leaves the file to it."""
    from shapehandles.data.meshes import _read_obj_triangles
    from shapehandles.data.polygons import read_obj_polygons

    rng = np.random.default_rng(seed)
    v = rng.normal(size=(int(rng.integers(3, 30)), 3))
    f = rng.integers(0, len(v), size=(int(rng.integers(1, 40)), 3))
    data = _obj_text(v, f, style).encode()
    ref_v, ref_f = read_obj_polygons(data, "x.obj")
    fast = _read_obj_triangles(data)
    if style in (3, 5):
        assert fast is None
    else:
        assert fast is not None
    if fast is not None:
        np.testing.assert_array_equal(fast[0], ref_v)
        np.testing.assert_array_equal(fast[1], np.array(ref_f))
    np.testing.assert_array_equal(np.array(ref_f), f)


def _off_text(v: np.ndarray, f: np.ndarray, style: int) -> str:
    """One OFF of ``v`` and triangles ``f`` in a writer's style: plain, tabs and CRLF line ends,
    face colours, indices written as floats, or a quad among the triangles."""
    vl = [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    fl = [("3.0 " if style == 3 else "3 ") + " ".join(str(i) for i in t) + (" 255 0 0" if style == 2 else "") for t in f]
    if style == 4:
        fl[-1] = f"4 {f[-1][0]} {f[-1][1]} {f[-1][2]} {f[-1][0]}"
    end = "\r\n" if style == 1 else "\n"
    body = [line.replace(" ", " \t") if style == 1 else line for line in vl + fl]
    return "OFF" + end + f"{len(v)} {len(f)} 0" + end + end.join(body) + end


@given(seed=st.integers(0, 10_000), style=st.integers(0, 4))
@settings(max_examples=40, deadline=None)
def test_the_numpy_off_reader_matches_the_polygon_reader(seed, style):
    """``_read_off_triangles`` (the fast path) gives exactly what ``read_off_polygons`` (the reference)
    gives, or declines (None) and leaves the file to it."""
    from shapehandles.data.meshes import _read_off_triangles
    from shapehandles.data.polygons import read_off_polygons

    rng = np.random.default_rng(seed)
    v = rng.normal(size=(int(rng.integers(3, 30)), 3)) * 10.0 ** rng.integers(-6, 6)
    f = rng.integers(0, len(v), size=(int(rng.integers(1, 40)), 3))
    data = _off_text(v, f, style).encode()
    ref = read_off_polygons(data)
    fast = _read_off_triangles(data)
    assert (fast is None) == (style in (2, 4))
    if fast is not None:
        np.testing.assert_array_equal(fast[1], f)
        if style == 3:  # the line reader wants integer indices; the fast path reads them anyway
            assert ref is None
            np.testing.assert_array_equal(fast[0], np.array([[float(f"{x:.9g}") for x in row] for row in v]))
        else:
            np.testing.assert_array_equal(fast[0], ref[0])
            np.testing.assert_array_equal(fast[1], np.array(ref[1]))


def test_reading_an_obj_or_off_imports_no_trimesh(tmp_path):
    """Parsing a user's OBJ or OFF pays for neither trimesh nor SciPy (about 1.2 s of start-up)."""
    import subprocess
    import sys

    box = trimesh.creation.box()
    box.export(tmp_path / "a.obj")
    box.export(tmp_path / "b.off")
    code = ("import sys; from shapehandles.data.meshes import load_mesh; "
            f"[load_mesh(p) for p in ({str(tmp_path / 'a.obj')!r}, {str(tmp_path / 'b.off')!r})]; "
            "print(sorted(m for m in ('trimesh', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
