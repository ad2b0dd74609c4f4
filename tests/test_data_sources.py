"""Sources in their published layouts: PSB, GRASS (real data, skipped when absent), PartNet and
ShapeNet (fixtures written here in their layouts), a folder of meshes, procedural shapes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from conftest import data_root
from shapehandles.data.cuboids import fit_part_cuboids
from shapehandles.data.points import union_surface_points
from shapehandles.data.procedural import CATEGORIES, generate, light_airplane, posed_animal
from shapehandles.data.sources import folder, grass, load_shape, partnet, procedural, psb, shapenet
from shapehandles.data.sources.base import seeded_split
from shapehandles.errors import ShapeHandlesError
from shapehandles.kernels.cuboid import corners

PSB = data_root() / "psb"
GRASS = data_root() / "grass_chairs" / "trainingData_chair.mat"


# --- PSB ---------------------------------------------------------------------------------


@pytest.mark.realdata
def test_every_psb_mesh_loads_normalises_and_fits():
    if not PSB.is_dir():
        pytest.skip(f"PSB data not found at {PSB} (set SHAPEHANDLES_DATA)")
    items = psb.list_items(PSB)
    assert len(items) >= 60 and {it.category for it in items} >= set(psb.CATEGORIES)
    for it in items:
        s = load_shape(it)
        v = s.mesh.vertices
        assert np.abs(0.5 * (v.min(0) + v.max(0))).max() < 1e-9
        assert np.linalg.norm(v, axis=1).max() == pytest.approx(1.0, abs=1e-9)
        assert len(s.labels) == len(s.mesh.faces)
        hs, parts = fit_part_cuboids(v, s.mesh.faces, s.labels)
        assert parts == s.meta["segments"] and len(hs) == min(parts, 30)
        assert np.all(np.isfinite(hs.params)) and np.all(hs.params[:, 3:6] > 0)


def _seg_layout(tmp_path, counts):
    off = tmp_path / "chair" / "off" / "7.off"
    off.parent.mkdir(parents=True)
    box = trimesh.creation.box()
    box.export(off)
    seg = tmp_path / "chair" / "seg" / "7"
    seg.mkdir(parents=True)
    for k, c in enumerate(counts):
        labels = np.arange(12) % c if c else np.arange(5)  # c == 0: a file with the wrong face count
        (seg / f"7_{k}.seg").write_text("\n".join(map(str, labels)) + "\n")
    return off


def test_psb_segmentation_rule_is_the_median_segment_count(tmp_path):
    _seg_layout(tmp_path, [2, 6, 0, 3, 4])  # valid counts 2, 6, 3, 4 -> lower median 3
    (it,) = psb.list_items(tmp_path)
    s = load_shape(it)
    assert s.meta == {"segmentation": "7_3.seg", "segments": 3}
    assert it.id == "psb_chair_7" and it.category == "chair" and it.split is None


# --- GRASS -------------------------------------------------------------------------------


def _corners_from_grass(b: np.ndarray) -> np.ndarray:
    """The 8 corners ``(K, 8, 3)`` straight from published boxes ``(12, K)`` (center, full lengths,
    axis1, axis2), read as the format's own box-drawing code reads them: axes normalised,
    axis3 = axis1 x axis2. (1,855 published boxes have axes of norm 0.70-1, so this matters.)"""
    c, L = b[0:3].T, b[3:6].T
    a1 = (b[6:9] / np.linalg.norm(b[6:9], axis=0)).T
    a2 = (b[9:12] / np.linalg.norm(b[9:12], axis=0)).T
    a3 = np.cross(a1, a2)
    signs = [(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    return np.stack([c + sx * L[:, :1] / 2 * a1 + sy * L[:, 1:2] / 2 * a2 + sz * L[:, 2:] / 2 * a3
                     for sx, sy, sz in signs], axis=1)


def _corner_set_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per box, the largest distance from a corner of one to the nearest corner of the other."""
    d = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1)  # (K, 8, 8)
    return np.maximum(d.min(1).max(1), d.min(2).max(1))


@pytest.mark.realdata
def test_every_grass_shape_converts_and_corners_match_the_original_numbers():
    if not GRASS.is_file():
        pytest.skip(f"GRASS data not found at {GRASS} (set SHAPEHANDLES_DATA)")
    raw = grass.read_boxes(str(GRASS))
    assert len(raw) == 2214
    dropped_total, ours, originals = 0, [], []
    for boxes in raw:
        params, dropped = grass.convert_boxes(boxes)
        dropped_total += dropped
        assert len(params) + dropped == boxes.shape[1] and len(params) > 0
        ours.append(params)
        originals.append(boxes[:, grass.valid_boxes(boxes)])
    mine = corners(torch.as_tensor(np.concatenate(ours))).numpy()
    theirs = _corners_from_grass(np.concatenate(originals, axis=1))
    assert _corner_set_distance(mine, theirs).max() < 1e-5  # the published axes are orthogonal to ~1e-6
    assert dropped_total == 18  # the README's "a few degenerate boxes"
    # the canonical-frame boxes of a loaded shape map back onto the original corners
    s = load_shape(grass.list_items(GRASS)[0])
    back = s.mesh.frame.to_source(corners(torch.as_tensor(s.cuboids.params)).numpy())
    assert _corner_set_distance(back, _corners_from_grass(raw[0])).max() < 1e-5
    assert np.linalg.norm(s.mesh.vertices, axis=1).max() == pytest.approx(1.0)


def test_grass_degenerate_boxes_are_dropped():
    good = np.array([0, 0, 0, 1, 2, 3, 1, 0, 0, 0, 1, 0], float)
    assert grass.convert_box(good) is not None
    np.testing.assert_allclose(grass.convert_box(good)[3:6], [0.5, 1.0, 1.5])
    for bad in (
        np.r_[good[:3], 0.0, good[4:]],  # a zero length
        np.r_[good[:6], 0, 0, 0, good[9:]],  # a zero axis
        np.r_[good[:9], 1, 0, 0],  # parallel axes
        np.r_[np.nan, good[1:]],
    ):
        assert grass.convert_box(bad) is None
    params, dropped = grass.convert_boxes(np.stack([good, good * 0], axis=1))
    assert params.shape == (1, 12) and dropped == 1


# --- PartNet (fixture in the data_v0 layout) ---------------------------------------------


def write_partnet(root, anno_id="1234", split="train"):
    """A PartNet ``data_v0/<anno_id>`` shape: 3 leaf parts, one made of two objs; a split file."""
    shape = root / "data_v0" / anno_id
    (shape / "objs").mkdir(parents=True)
    boxes = {
        "original-1": ((0.0, 0.45, 0.0), (0.5, 0.06, 0.5)),  # seat
        "original-2": ((0.0, 0.8, -0.22), (0.5, 0.6, 0.05)),  # back
        "new-3": ((-0.2, 0.2, 0.0), (0.04, 0.4, 0.4)),  # left legs panel
        "new-4": ((0.2, 0.2, 0.0), (0.04, 0.4, 0.4)),  # right legs panel
    }
    for name, (c, e) in boxes.items():
        trimesh.creation.box(extents=e, transform=trimesh.transformations.translation_matrix(c)).export(
            shape / "objs" / f"{name}.obj")
    tree = [{"text": "Chair", "name": "chair", "id": 0, "objs": list(boxes), "children": [
        {"text": "Chair Seat", "name": "chair_seat", "id": 1, "objs": ["original-1"], "children": [
            {"text": "Seat Surface", "name": "seat_surface", "id": 4, "objs": ["original-1"]}]},
        {"text": "Chair Back", "name": "chair_back", "id": 2, "objs": ["original-2"]},
        {"text": "Chair Base", "name": "chair_base", "id": 3, "objs": ["new-3", "new-4"]},
    ]}]
    (shape / "result_after_merging.json").write_text(json.dumps(tree))
    (shape / "meta.json").write_text(json.dumps({"model_cat": "Chair", "anno_id": anno_id, "model_id": "abc"}))
    stats = root / "stats" / "train_val_test_split"
    stats.mkdir(parents=True, exist_ok=True)
    (stats / f"Chair.{split}.json").write_text(json.dumps([{"anno_id": anno_id, "model_id": "abc"}]))
    return shape, boxes


def test_partnet_layout_gives_leaf_parts_and_the_official_split(tmp_path):
    shape, boxes = write_partnet(tmp_path)
    (it,) = partnet.list_items(tmp_path)
    assert (it.id, it.category, it.split) == ("partnet_1234", "chair", "train")
    assert partnet.list_items(tmp_path / "data_v0")[0] == it
    s = load_shape(it)
    assert s.meta["part_names"] == ["seat_surface", "chair_back", "chair_base"]
    assert len(np.unique(s.labels)) == 3 and len(s.labels) == len(s.mesh.faces) == 12 * 4
    hs, parts = fit_part_cuboids(s.mesh.vertices, s.mesh.faces, s.labels)
    assert parts == 3
    base = hs.params[np.argmax(hs.params[:, 3:6].prod(1))]
    half = s.mesh.frame.scale * base[3:6]
    np.testing.assert_allclose(np.sort(half), np.sort([0.22, 0.2, 0.2]), atol=1e-9)  # both leg panels


def test_partnet_bad_hierarchy_fails_with_the_path(tmp_path):
    shape, _ = write_partnet(tmp_path)
    (shape / "result_after_merging.json").write_text("{not json")
    with pytest.raises(ShapeHandlesError, match="result_after_merging.json"):
        load_shape(partnet.list_items(tmp_path)[0])


# --- ShapeNet (fixture in the v2 and v1 layouts) -----------------------------------------


def write_shapenet(root):
    v2 = root / "03001627" / "aaa" / "models" / "model_normalized.obj"
    v1 = root / "02691156" / "bbb" / "model.obj"
    for p in (v2, v1):
        p.parent.mkdir(parents=True)
        trimesh.creation.box(extents=(1, 2, 3)).export(p)
    (root / "03001627" / "ccc").mkdir()  # a model folder without a mesh is skipped
    (root / "all.csv").write_text("id,synsetId,subSynsetId,modelId,split\n1,03001627,03001627,aaa,test\n")
    return v2, v1


def test_shapenet_layouts_and_official_split(tmp_path):
    write_shapenet(tmp_path)
    items = shapenet.list_items(tmp_path)
    assert [(i.id, i.category, i.split) for i in items] == [
        ("shapenet_02691156_bbb", "airplane", None), ("shapenet_03001627_aaa", "chair", "test")]
    s = load_shape(items[1])
    assert s.labels is None and len(s.mesh.faces) == 12
    with pytest.raises(ShapeHandlesError, match="no ShapeNet models"):
        shapenet.list_items(tmp_path / "03001627" / "ccc")


# --- a folder of meshes ------------------------------------------------------------------


def test_folder_source_finds_meshes_and_sidecar_segmentations(tmp_path):
    (tmp_path / "chairs").mkdir()
    trimesh.creation.box().export(tmp_path / "chairs" / "a.obj")
    (tmp_path / "chairs" / "a.seg").write_text("\n".join(["0"] * 6 + ["1"] * 6))
    trimesh.creation.icosphere(1).export(tmp_path / "b.ply")
    (tmp_path / "notes.txt").write_text("not a mesh")
    items = folder.list_items(tmp_path)
    assert [(i.id, i.category) for i in items] == [("b", "misc"), ("chairs__a", "chairs")]
    assert load_shape(items[0]).labels is None
    assert list(np.unique(load_shape(items[1]).labels)) == [0, 1]


def test_folder_source_follows_symlinked_class_folders_once(tmp_path):
    store, root = tmp_path / "store" / "Jet", tmp_path / "root"
    store.mkdir(parents=True)
    root.mkdir()
    trimesh.creation.box().export(store / "a.obj")
    (root / "Jet").symlink_to(store, target_is_directory=True)
    (root / "Jet" / "loop").symlink_to(root, target_is_directory=True)  # a cycle must end
    items = folder.list_items(root)
    assert [(i.id, i.category) for i in items] == [("Jet__a", "airplane")]


# --- procedural --------------------------------------------------------------------------


@pytest.mark.parametrize("category", CATEGORIES)
def test_procedural_is_deterministic_per_seed_and_varied(category):
    a, b, c = generate(category, 5), generate(category, 5), generate(category, 6)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.part_names == b.part_names
    assert not (a.vertices.shape == c.vertices.shape and np.allclose(a.vertices, c.vertices))
    assert len(a.labels) == len(a.faces) and a.labels.max() == len(a.part_names) - 1
    for k in range(len(a.part_names)):  # every part is a closed mesh
        part = trimesh.Trimesh(a.vertices, a.faces[a.labels == k], process=True)
        assert part.is_watertight, (category, a.part_names[k])
    # structure varies, not only proportions
    structures = {tuple(sorted(generate(category, s).part_names)) for s in range(40)}
    assert len(structures) >= 5


def test_posed_animals_are_seeded_and_their_standing_twins_unchanged():
    """A posed animal is its seed's standing animal with legs turned and the body pitched: the same
    parts, the torso moved rigidly, a different stance; the standing generator is untouched by the pose."""
    a, b = posed_animal(7), posed_animal(7)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    standing = generate("animal", 7)
    assert a.part_names == standing.part_names and np.array_equal(a.faces, standing.faces)
    assert not np.allclose(a.vertices, standing.vertices)
    torso = np.unique(a.faces[a.labels == a.part_names.index("torso")])[::7]
    distances = lambda v: np.linalg.norm(v[torso, None] - v[None, torso], axis=-1)
    np.testing.assert_allclose(distances(a.vertices), distances(standing.vertices), atol=1e-9)  # moved rigidly
    heights = [np.ptp(posed_animal(s).vertices[:, 1]) / np.ptp(generate("animal", s).vertices[:, 1]) for s in range(20)]
    assert np.std(heights) > 0.05  # poses vary: some crouch or sprawl, some rear up


def test_light_airplanes_are_seeded_with_the_nose_at_plus_z_and_their_kinds_vary():
    """Propeller planes and biplanes carry a propeller at the front (+Z) and the tail at the back;
    biplanes have two wings a side and struts; gliders neither propeller nor struts."""
    np.testing.assert_array_equal(light_airplane(3).vertices, light_airplane(3).vertices)
    kinds = set()
    for seed in range(30):
        s = light_airplane(seed)
        z = {name: s.vertices[np.unique(s.faces[s.labels == k]), 2].mean() for k, name in enumerate(s.part_names)}
        assert z["vertical_fin"] < 0 < z["wing"] and (z.get("propeller", 1.0) > z["wing"])
        kinds.add((s.part_names.count("wing"), "propeller" in s.part_names, "strut" in s.part_names))
    assert kinds == {(2, True, False), (4, True, True), (2, False, False)}


def test_procedural_structures_cover_the_advertised_variety():
    names = {cat: [generate(cat, s).part_names for s in range(60)] for cat in CATEGORIES}
    legs = {n.count("leg") for n in names["chair"]}
    assert 4 in legs and 0 in legs  # four legs, and pedestals / panels
    assert {n.count("back_slat") for n in names["chair"]} >= {0, 2, 3}
    assert any("arm_rest" in n for n in names["chair"])
    assert {n.count("engine") for n in names["airplane"]} == {0, 2, 4}
    assert any("shelf" in n for n in names["table"]) and any("column" in n for n in names["table"])
    assert any("horn" in n for n in names["animal"]) and all(n.count("leg") == 4 for n in names["animal"])
    assert {n.count("vertical_fin") for n in names["airplane"]} == {1, 2}


def test_procedural_source_items_are_stable():
    a = procedural.list_items(8, seed=3)
    assert a == procedural.list_items(8, seed=3) and a != procedural.list_items(8, seed=4)
    assert [i.category for i in a[:4]] == list(CATEGORIES)
    with pytest.raises(ShapeHandlesError, match="unknown procedural categories"):
        procedural.list_items(2, categories=("dragon",))


def test_union_surface_points_skip_the_inside_of_overlapping_parts():
    import igl

    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.box(extents=(1, 1, 1), transform=trimesh.transformations.translation_matrix((0.5, 0, 0)))
    v = np.concatenate([a.vertices, b.vertices])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    labels = np.r_[np.zeros(12, int), np.ones(12, int)]
    p = union_surface_points(v, f, labels, 4000, seed=0).astype(np.float64)
    assert p.shape == (4000, 3)
    # on the union's surface: on some face plane of the union box [-0.5, 1] x [-0.5, 0.5]^2 ...
    lo, hi = np.array([-0.5, -0.5, -0.5]), np.array([1.0, 0.5, 0.5])
    on_face = (np.abs(p - lo) < 1e-9) | (np.abs(p - hi) < 1e-9)
    assert on_face.any(1).all()
    # ... and never strictly inside either box
    for part in (a, b):
        w = igl.fast_winding_number(np.asarray(part.vertices), np.asarray(part.faces, np.int64), p)
        assert (w < 0.6).all()
    # uniform over the union's area (area 2*1.5 + 2*1.5 + 2*1 = 8; the x = -0.5 end is 1 of it)
    assert (np.abs(p[:, 0] + 0.5) < 1e-9).mean() == pytest.approx(1 / 8, abs=0.02)


def test_seeded_split_is_about_80_10_10_and_stable():
    ids = [f"s{i}" for i in range(4000)]
    splits = [seeded_split(i, 0) for i in ids]
    assert splits == [seeded_split(i, 0) for i in ids]
    frac = {s: splits.count(s) / len(ids) for s in ("train", "val", "test")}
    assert frac["train"] == pytest.approx(0.8, abs=0.03) and frac["val"] == pytest.approx(0.1, abs=0.02)
    assert splits != [seeded_split(i, 1) for i in ids]


def test_partnet_prepare_and_fit_cuboids_on_the_shape_folder(tmp_path):
    from conftest import run_cli
    from shapehandles.data.prepare import RecordSettings, prepare
    from shapehandles.handle_file import load_handles

    shape, _ = write_partnet(tmp_path, "1234", "val")
    write_partnet(tmp_path, "77", "test")
    out = tmp_path / "ds"
    m = prepare(partnet.list_items(tmp_path), RecordSettings("partnet", points=64), out, progress=False)
    assert m["counts"]["done"] == 2 and m["by_split"] == {"test": 1, "val": 1}
    rec = load_handles(out / "shapes" / "partnet_1234.json")
    assert rec.meta["split"] == "val" and rec.meta["split_rule"] == "official" and len(rec) == 3
    proc = run_cli("fit-cuboids", shape, "-o", tmp_path / "boxes.json")
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(load_handles(tmp_path / "boxes.json").params, rec.params)


def test_hidden_files_and_resource_forks_are_not_shapes(tmp_path):
    junk = b"\x00\x05\x16\x07" + bytes(200)  # what a macOS resource fork starts with
    trimesh.creation.box().export(tmp_path / "a.obj")
    for name in ("._a.obj", "__MACOSX/._a.obj", "__MACOSX/b.obj", ".cache/c.obj", "sub/._d.off"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(junk)
    assert [i.id for i in folder.list_items(tmp_path)] == ["a"]
    psb_root = tmp_path / "psb"
    (psb_root / "chair" / "off").mkdir(parents=True)
    trimesh.creation.box().export(psb_root / "chair" / "off" / "1.off")
    (psb_root / "chair" / "off" / "._1.off").write_bytes(junk)
    assert [i.id for i in psb.list_items(psb_root)] == ["psb_chair_1"]
