"""PCA cuboids from part segmentations and the fit-cuboids command."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from conftest import assert_clean_failure, run_cli
from shapehandles.data.cuboids import (
    CuboidFitConfig,
    fit_part_cuboids,
    fit_pca_cuboid,
    keep_largest,
    read_seg,
    split_components,
    split_part,
)
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.handles import get_handle_type
from shapehandles.kernels.cuboid import corners
from shapehandles.kernels.rotation import rotation_6d_to_matrix
from shapehandles.kernels.similarity import probe_grid, similarity

CUBOID = get_handle_type("cuboid")
FIT_TOL = 1e-6  # exact geometry: PCA of a box's surface has the box's axes


def _posed(mesh: trimesh.Trimesh, seed: int) -> tuple[trimesh.Trimesh, np.ndarray]:
    T = trimesh.transformations.random_rotation_matrix(np.random.default_rng(seed).random(3))
    T[:3, 3] = np.random.default_rng(seed + 100).uniform(-0.3, 0.3, 3)
    return mesh.copy().apply_transform(T), T


def _box_params(extents, T) -> np.ndarray:
    R = T[:3, :3]
    return np.concatenate([T[:3, 3], np.asarray(extents) / 2, R[:, 0], R[:, 1]])


def _corner_set_distance(a: np.ndarray, b: np.ndarray) -> float:
    ca, cb = (corners(torch.as_tensor(p, dtype=torch.float64)).numpy() for p in (a, b))
    d = np.linalg.norm(ca[:, None] - cb[None], axis=-1)
    return max(d.min(0).max(), d.min(1).max())


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("extents", [(0.8, 0.5, 0.2), (0.6, 0.6, 0.1), (0.3, 0.3, 0.3), (0.9, 0.2, 0.2)])
def test_pca_box_of_an_analytic_box_recovers_it(seed, extents):
    """Distinct extents and the ambiguous cases (a square plate, a cube, a square bar)."""
    box, T = _posed(trimesh.creation.box(extents=extents), seed)
    fit = fit_pca_cuboid(box.vertices, box.faces)
    truth = _box_params(extents, T)
    assert _corner_set_distance(fit, truth) < 0.01 * max(extents)
    probes = probe_grid(4).double()
    sim = similarity(torch.as_tensor(fit), torch.as_tensor(truth), probes, CUBOID.distance)
    assert float(sim) < 1e-3
    np.testing.assert_allclose(np.sort(fit[3:6]), np.sort(np.asarray(extents) / 2), rtol=0.01)


def test_pca_axes_are_right_handed_and_in_the_core_convention():
    box, T = _posed(trimesh.creation.box(extents=(0.8, 0.5, 0.2)), 7)
    fit = torch.as_tensor(fit_pca_cuboid(box.vertices, box.faces))
    R = rotation_6d_to_matrix(fit[6:9], fit[9:12])
    assert float(torch.det(R)) == pytest.approx(1.0, abs=FIT_TOL)
    np.testing.assert_allclose(R[:, 0].numpy(), fit[6:9].numpy(), atol=FIT_TOL)  # r1 is the first axis
    # largest extent first (PCA order), and every vertex inside the (closed) box
    assert fit[3] >= fit[4] >= fit[5]
    inside = CUBOID.signed_distance(torch.as_tensor(box.vertices), fit)
    assert float(inside.max()) < 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_pca_box_of_a_rotated_cylinder_has_the_right_axis(seed):
    cyl, T = _posed(trimesh.creation.cylinder(radius=0.08, height=1.0, sections=32), seed)
    fit = fit_pca_cuboid(cyl.vertices, cyl.faces)
    axis = T[:3, 2]  # trimesh's cylinder runs along its local z
    assert abs(float(np.dot(fit[6:9], axis))) > 0.999
    assert fit[3] == pytest.approx(0.5, abs=1e-6)  # half the height along that axis
    assert fit[4] == pytest.approx(0.08, rel=0.02) and fit[5] == pytest.approx(0.08, rel=0.02)
    np.testing.assert_allclose(fit[0:3], T[:3, 3], atol=1e-6)


def test_keep_largest_by_volume():
    rng = np.random.default_rng(0)
    params = np.concatenate([rng.normal(size=(40, 3)), rng.uniform(0.01, 0.5, (40, 3)),
                             np.tile([1.0, 0, 0, 0, 1, 0], (40, 1))], axis=1)
    kept = keep_largest(params, 30)
    vol = np.prod(params[:, 3:6], axis=1)
    expect = params[np.argsort(-vol)[:30]]
    np.testing.assert_array_equal(kept, expect)
    np.testing.assert_array_equal(keep_largest(params[:5], 30), params[:5][np.argsort(-vol[:5])])


def _parts_mesh(n_parts: int):
    rng = np.random.default_rng(n_parts)
    vs, fs, ls, truths, off = [], [], [], [], 0
    for k in range(n_parts):
        ext = rng.uniform(0.05, 0.4, 3)
        b, T = _posed(trimesh.creation.box(extents=ext), k)
        vs.append(b.vertices), fs.append(b.faces + off), ls.append(np.full(len(b.faces), 10 * k + 3))
        truths.append(_box_params(ext, T))
        off += len(b.vertices)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(ls), np.array(truths)


def test_one_box_per_part_and_the_largest_30_kept():
    v, f, labels, truths = _parts_mesh(35)
    hs, parts = fit_part_cuboids(v, f, labels, CuboidFitConfig(max_cuboids=30))
    assert parts == 35 and hs.type == "cuboid" and len(hs) == 30
    vol = np.prod(truths[:, 3:6], axis=1)
    expect = truths[np.argsort(-vol)[:30]]
    for fit, truth in zip(hs.params, expect):
        assert _corner_set_distance(fit, truth) < 0.01


def test_segmentation_must_match_the_faces(tmp_path):
    v, f, labels, _ = _parts_mesh(2)
    with pytest.raises(Exception, match="labels but the mesh has"):
        fit_part_cuboids(v, f, labels[:-1])
    (tmp_path / "a.seg").write_text("1\n2\nx\n")
    with pytest.raises(Exception, match="one integer per line"):
        read_seg(tmp_path / "a.seg")
    (tmp_path / "b.seg").write_text("1\n2\n")
    with pytest.raises(Exception, match="2 labels for a mesh with 3 faces"):
        read_seg(tmp_path / "b.seg", 3)


def _write_parts(tmp_path):
    v, f, labels, truths = _parts_mesh(3)
    mesh = tmp_path / "shape.obj"
    trimesh.Trimesh(v, f, process=False).export(mesh)
    seg = tmp_path / "shape.seg"
    seg.write_text("\n".join(map(str, labels)) + "\n")
    return mesh, seg, v, f, labels, truths


def test_fit_cuboids_command_with_a_seg_file(tmp_path):
    mesh, seg, v, *_ = _write_parts(tmp_path)
    out = tmp_path / "boxes.json"
    proc = run_cli("fit-cuboids", mesh, "--segmentation", seg, "-o", out)
    assert proc.returncode == 0, proc.stderr
    hs = load_handles(out)
    assert hs.type == "cuboid" and len(hs) == 3 and hs.frame is not None
    # canonical-frame boxes map back over the source vertices
    src_corners = hs.frame.to_source(corners(torch.as_tensor(hs.params)).numpy().reshape(-1, 3))
    assert np.abs(src_corners).max() == pytest.approx(np.abs(v).max(), rel=0.02)


def test_fit_cuboids_command_with_a_folder_of_part_meshes(tmp_path):
    mesh, seg, v, f, labels, truths = _write_parts(tmp_path)
    parts = tmp_path / "parts"
    parts.mkdir()
    for k, lab in enumerate(np.unique(labels)):
        trimesh.Trimesh(v, f[labels == lab], process=False).export(parts / f"part{k}.obj")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run_cli("fit-cuboids", mesh, "--segmentation", parts, "-o", a).returncode == 0
    assert run_cli("fit-cuboids", mesh, "--segmentation", seg, "-o", b).returncode == 0
    pa, pb = load_handles(a).params, load_handles(b).params
    assert len(pa) == len(pb) == 3
    for x in pa:
        assert min(_corner_set_distance(x, y) for y in pb) < 0.01


def test_fit_cuboids_command_fails_cleanly(tmp_path):
    mesh, seg, *_ = _write_parts(tmp_path)
    bad = tmp_path / "bad.seg"
    bad.write_text("1\n2\n")
    assert_clean_failure(run_cli("fit-cuboids", mesh, "--segmentation", bad, "-o", tmp_path / "x.json"), "bad.seg")
    assert_clean_failure(run_cli("fit-cuboids", mesh, "-o", tmp_path / "x.json"), "--segmentation")
    (tmp_path / "noise.glb").write_bytes(np.random.default_rng(0).bytes(5000))  # not a mesh at all
    assert_clean_failure(run_cli("fit-cuboids", tmp_path / "noise.glb", "--segmentation", seg, "-o", tmp_path / "x.json"),
                         "noise.glb")
    assert not (tmp_path / "x.json").exists()


def _polygon_parts() -> tuple[np.ndarray, list[list[int]], list[int]]:
    """A box of 6 quads (part 0) beside a pentagonal prism (part 1: 2 pentagons, 5 quads)."""
    box = [[x, y, z] for x in (0, 2) for y in (0, 1) for z in (0, 0.5)]
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    ang = 2 * np.pi * np.arange(5) / 5
    ring = np.c_[3 + 0.5 * np.cos(ang), 0.5 * np.sin(ang), np.zeros(5)]
    prism = np.r_[ring, ring + [0, 0, 1.5]].tolist()
    caps = [[8 + k for k in range(5)][::-1], [13 + k for k in range(5)]]
    sides = [[8 + k, 8 + (k + 1) % 5, 13 + (k + 1) % 5, 13 + k] for k in range(5)]
    polys = quads + caps + sides
    return np.array(box + prism, dtype=float), polys, [0] * 6 + [1] * 7


def _write_polygon_files(tmp_path):
    v, polys, labels = _polygon_parts()
    obj, off = tmp_path / "ngon.obj", tmp_path / "ngon.off"
    obj.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(
        "f " + " ".join(str(i + 1) for i in p) + "\n" for p in polys))
    off.write_text(f"OFF\n{len(v)} {len(polys)} 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in v) + "".join(
        f"{len(p)} " + " ".join(map(str, p)) + "\n" for p in polys))
    seg = tmp_path / "ngon.seg"
    seg.write_text("\n".join(map(str, labels)) + "\n")
    return obj, off, seg, labels


def test_polygon_labels_are_carried_to_their_triangles(tmp_path):
    from shapehandles.data.meshes import load_mesh

    obj, off, seg, labels = _write_polygon_files(tmp_path)
    per_triangle = [0] * 12 + [1] * (2 * 3 + 5 * 2)
    tri_seg = tmp_path / "tri.seg"
    tri_seg.write_text("\n".join(map(str, per_triangle)) + "\n")
    for mesh in (obj, off):
        m = load_mesh(mesh)
        assert len(m.faces) == 28 and m.face_map.count == 13
        np.testing.assert_array_equal(read_seg(seg, len(m.faces), m.face_map), per_triangle)
        np.testing.assert_array_equal(read_seg(tri_seg, len(m.faces), m.face_map), per_triangle)  # also fine
        out = tmp_path / f"{mesh.suffix[1:]}.json"
        proc = run_cli("fit-cuboids", mesh, "--segmentation", seg, "-o", out)
        assert proc.returncode == 0, proc.stderr
        hs = load_handles(out)
        box = hs.frame.to_source(corners(torch.as_tensor(hs.params[np.argmax(hs.params[:, 3])])).numpy())
        np.testing.assert_allclose(np.sort(box, axis=0)[[0, -1]], [[0, 0, 0], [2, 1, 0.5]], atol=1e-6)
    bad = tmp_path / "bad.seg"
    bad.write_text("0\n1\n")
    assert_clean_failure(run_cli("fit-cuboids", obj, "--segmentation", bad, "-o", tmp_path / "x.json"),
                         "2 labels for a mesh with 13 faces (28 triangles)")


# --- splitting coarse parts into pieces ---------------------------------------------------

SPLIT = CuboidFitConfig(split_ratio=0.6)


def _pi_part() -> tuple[np.ndarray, np.ndarray]:
    """Two legs under a top rail (a frame like COSEG's legs and stretchers under one label) as ONE
    connected surface (stacked blocks share their corner vertices): one box around it is 60 % empty."""
    legs = [(x, (-1.0, 0.8), (-0.1, 0.1)) for x in ((-0.6, -0.4), (0.4, 0.6))]
    rail = [(x, (0.8, 1.0), (-0.1, 0.1)) for x in ((-0.6, -0.4), (-0.4, 0.4), (0.4, 0.6))]
    boxes = []
    for lo_hi in legs + rail:
        lo, hi = np.array(lo_hi).T
        boxes.append(trimesh.creation.box(extents=hi - lo).apply_translation((lo + hi) / 2))
    m = trimesh.util.concatenate(boxes)
    m.merge_vertices()
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_the_frame_is_one_piece_until_split():
    v, f = _pi_part()
    comp, _ = split_components(f, np.zeros(len(f), np.int64))
    assert comp.max() == 0  # connected, so only a cut can separate the legs from the bar
    assert len(split_part(v, f, CuboidFitConfig())) == 1  # split_ratio 0: the paper's one box per part


@pytest.mark.parametrize("seed", range(3))
def test_split_part_separates_the_legs_from_their_rail(seed):
    v, f = _pi_part()
    T = trimesh.transformations.random_rotation_matrix(np.random.default_rng(seed).random(3))
    v = trimesh.transform_points(v, T)
    pieces = split_part(v, f, SPLIT)
    assert len(pieces) == 3
    # the pieces partition the part's faces
    rows = np.sort(np.concatenate(pieces), axis=1)
    assert len(rows) == len(f) and len(np.unique(rows, axis=0)) == len(np.unique(np.sort(f, axis=1), axis=0))
    whole = np.prod(fit_pca_cuboid(v, f)[3:6])
    split = sum(np.prod(fit_pca_cuboid(v, p)[3:6]) for p in pieces)
    assert split < 0.6 * whole
    assert split == pytest.approx(0.009 + 0.009 + 0.006, rel=0.05)  # the two legs' and the rail's boxes (/8)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("extents", [(0.8, 0.5, 0.2), (0.3, 0.3, 0.3), (1.0, 0.1, 0.1)])
def test_a_box_like_part_is_never_split(seed, extents):
    box, _ = _posed(trimesh.creation.box(extents=extents).subdivide().subdivide(), seed)
    assert len(split_part(np.asarray(box.vertices), np.asarray(box.faces), SPLIT)) == 1


def test_fit_part_cuboids_splits_only_when_asked():
    v, f = _pi_part()
    labels = np.zeros(len(f), np.int64)
    plain, n_plain = fit_part_cuboids(v, f, labels)
    split, n_split = fit_part_cuboids(v, f, labels, SPLIT)
    assert n_plain == len(plain) == 1 and "split_ratio" not in plain.meta
    assert n_split == len(split) == 3 and split.meta["split_ratio"] == 0.6
    q = np.einsum("kpi,kij->kpj", v[None] - split.params[:, None, :3], _axes(split.params))
    inside = (np.abs(q) <= split.params[:, None, 3:6] + 1e-9).all(-1).any(0)
    assert inside.all()  # every vertex lies in some piece's box
    with pytest.raises(ShapeHandlesError, match="--split-parts must be in"):
        fit_part_cuboids(v, f, labels, CuboidFitConfig(split_ratio=1.0))


def _axes(params: np.ndarray) -> np.ndarray:
    r1, r2 = params[:, 6:9], params[:, 9:12]
    return np.stack([r1, r2, np.cross(r1, r2)], -1)


def test_fit_cuboids_command_splits_parts(tmp_path):
    v, f = _pi_part()
    mesh, seg = tmp_path / "frame.obj", tmp_path / "frame.seg"
    trimesh.Trimesh(v, f, process=False).export(mesh)
    seg.write_text("\n".join(["1"] * len(f)) + "\n")
    out = tmp_path / "frame.json"
    proc = run_cli("fit-cuboids", mesh, "--segmentation", seg, "--split-parts", "0.6", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert len(load_handles(out).params) == 3 and "pieces of parts" in proc.stdout
    assert_clean_failure(run_cli("fit-cuboids", mesh, "--segmentation", seg, "--split-parts", "1.5", "-o", out),
                         "--split-parts")
