"""Real sources in ``prepare``: COSEG edge segmentations, class folders (category maps, infomr,
TOSCA-style flat folders), the per-shape time limit, and their bad inputs.

Hand-made meshes pin the exact rules; the real COSEG files (skipped when absent) check that the
edge order is MeshCNN's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_failure, data_root, run_cli

from shapehandles.cli.main import main as cli_main
from shapehandles.data.cuboids import split_components
from shapehandles.data.sources import coseg, folder
from shapehandles.errors import ShapeHandlesError

COSEG = data_root() / "coseg_chairs"

# two unit squares apart, two triangles each; file faces in this order
SQUARES_V = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (3, 0, 0), (4, 0, 0), (4, 1, 0), (3, 1, 0)]
SQUARES_F = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]
# MeshCNN order: f0 (0,1)e0 (1,2)e1 (2,0)e2; f1 (0,2)=e2 (2,3)e3 (3,0)e4; f2 e5 e6 (6,4)e7; f3 (4,6)=e7 e8 e9
SQUARES_ESEG = [3, 3, 1, 3, 3, 3, 3, 2, 1, 3]


def write_obj(path: Path, vertices, polygons) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + ["f " + " ".join(str(i + 1) for i in p) for p in polygons]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_coseg(root: Path, name: str, vertices, polygons, labels) -> None:
    write_obj(root / "meshes" / f"{name}.obj", vertices, polygons)
    (root / "seg").mkdir(parents=True, exist_ok=True)
    (root / "seg" / f"{name}.eseg").write_text("".join(f"{k}\n" for k in labels))


def run_inproc(capsys, *argv) -> tuple[int, str]:
    """Run ``shapehandles ARGV`` in this process (one torch import for the module): (exit code, stderr)."""
    try:
        cli_main([str(a) for a in argv])
        code = 0
    except SystemExit as e:
        code = e.code or 0
    return code, capsys.readouterr().err


def test_eseg_edge_order_majority_ties_and_components():
    sides, owner, n = coseg.edge_index(SQUARES_F)
    assert n == 10
    assert sides.tolist() == [0, 1, 2, 2, 3, 4, 5, 6, 7, 7, 8, 9]
    assert owner.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    labels = coseg.face_labels_from_edges(SQUARES_F, np.array(SQUARES_ESEG))
    assert labels.tolist() == [3, 3, 3, 1]  # f3 sees 2, 1, 3: a tie goes to the smallest
    parts, part_labels = split_components(np.array(SQUARES_F), labels)
    # label 3 covers the left square and f2 of the right one (apart: two parts); f3 shares
    # vertices with f2 but has another label
    assert parts.tolist() == [0, 0, 1, 2]
    assert part_labels.tolist() == [3, 3, 1]
    with pytest.raises(ShapeHandlesError, match="9 edge labels but the mesh has 10 edges"):
        coseg.face_labels_from_edges(SQUARES_F, np.array(SQUARES_ESEG[:9]))


def test_coseg_edges_are_counted_on_the_file_polygons_not_the_triangles(tmp_path):
    # a quad (4 edges, its diagonal is no edge) then a triangle sharing the quad's side (1, 2)
    v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0.5, 0.3)]
    write_coseg(tmp_path, "0001", v, [[0, 1, 2, 3], [2, 1, 4]], [1, 1, 1, 2, 2, 2])
    (item,) = coseg.list_items(tmp_path)
    assert (item.id, item.category) == ("coseg_0001", "chair")
    shape = coseg.load(item)
    assert len(shape.mesh.faces) == 3
    assert shape.labels.tolist() == [0, 0, 1]  # both halves of the quad: part 0 (label 1)
    assert shape.meta["part_labels"] == [1, 2]


def test_coseg_bad_shape_is_listed_with_its_reason_and_a_rerun_resumes(tmp_path, capsys):
    root, out = tmp_path / "coseg", tmp_path / "out"
    write_coseg(root, "0001", SQUARES_V, SQUARES_F, SQUARES_ESEG)
    write_coseg(root, "0002", SQUARES_V, SQUARES_F, SQUARES_ESEG[:9])
    argv = ["prepare", "coseg", "--root", root, "-o", out, "--quiet"]
    code, err = run_inproc(capsys, *argv)
    assert code == 0, err
    m = json.loads((out / "manifest.json").read_text())
    assert (m["counts"]["done"], m["counts"]["failed"]) == (1, 1)
    assert m["failures"][0]["id"] == "coseg_0002" and "9 edge labels but the mesh has 10 edges" in m["failures"][0]["reason"]
    done = (out / "shapes" / "coseg_0001.json").read_bytes()
    write_coseg(root, "0002", SQUARES_V, SQUARES_F, SQUARES_ESEG)  # fixed: the rerun retries only it
    code, err = run_inproc(capsys, *argv)
    assert code == 0, err
    m = json.loads((out / "manifest.json").read_text())
    assert (m["counts"]["done"], m["counts"]["failed"], m["last_run"]["processed"]) == (2, 0, 1)
    assert (out / "shapes" / "coseg_0001.json").read_bytes() == done
    rec = json.loads((out / "shapes" / "coseg_0002.json").read_text())
    assert len(rec["params"]) == 3 and rec["meta"]["part_labels"] == [3, 3, 1]


def test_real_coseg_edge_order_and_prepare(tmp_path, capsys):
    if not (COSEG / "seg").is_dir():
        pytest.skip(f"COSEG data not found at {COSEG} (set SHAPEHANDLES_DATA)")
    from shapehandles.data.polygons import read_obj_polygons

    items = coseg.list_items(COSEG)[:3]
    for it in items:  # the README's check of the order: most faces' three edges agree
        _, polys = read_obj_polygons(Path(it.path).read_bytes(), it.path)
        sides, _, _ = coseg.edge_index(polys)
        lab = coseg.read_eseg(COSEG / "seg" / f"{Path(it.path).stem}.eseg")[sides].reshape(-1, 3)
        assert np.mean((lab == lab[:, :1]).all(1)) > 0.9, it.id
    out = tmp_path / "c"
    code, err = run_inproc(capsys, "prepare", "coseg", "--root", COSEG, "-o", out, "--limit", 3, "--quiet")
    assert code == 0, err
    m = json.loads((out / "manifest.json").read_text())
    assert m["counts"]["done"] == 3 and m["by_category"] == {"chair": 3}
    rec = json.loads((out / "shapes" / "coseg_0001.json").read_text())
    assert rec["meta"]["parts"] == len(rec["params"]) >= 2  # one cuboid per connected part
    assert set(rec["meta"]["part_labels"]) <= {1, 2, 3}
    assert np.load(out / "shapes" / "coseg_0001.points.npy").shape == (1024, 3)


def test_real_coseg_split_parts_make_tighter_boxes():
    """``--split-parts 0.6`` (the shipped chair-cuboid's data): the legs and stretchers that COSEG
    labels as one piece become several boxes, and the supervision's IoU against the mesh rises."""
    if not (COSEG / "seg").is_dir():
        pytest.skip(f"COSEG data not found at {COSEG} (set SHAPEHANDLES_DATA)")
    from shapehandles.data.prepare import RecordSettings, make_record
    from shapehandles.eval.evaluator import evaluate_pair
    from shapehandles.eval.shapes import load_shape

    gains = []
    for it in coseg.list_items(COSEG)[:3]:
        plain, _ = make_record(it, RecordSettings("coseg", points=16))
        split, _ = make_record(it, RecordSettings("coseg", points=16, split_parts=0.6))
        assert len(split.params) >= len(plain.params) and split.meta["split_ratio"] == 0.6
        gt = load_shape(it.path)
        gains.append(evaluate_pair(split, gt, surface=False)["iou"] - evaluate_pair(plain, gt, surface=False)["iou"])
    assert min(gains) > -0.02 and max(gains) > 0.1, gains  # chair 0001: +0.17; the others have no frame to split


def test_folder_category_map_infomr_and_one_category(tmp_path):
    tri = ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [[0, 1, 2]])
    for rel in ("Jet/a.obj", "Biplane/b.obj", "Lamp/c.obj"):
        write_obj(tmp_path / "classes" / rel, *tri)
    cats = {it.id: (it.category, it.source_class) for it in folder.list_items(tmp_path / "classes", category_map="Jet=airplane,Biplane=plane")}
    assert cats == {"Biplane__b": ("plane", "Biplane"), "Jet__a": ("airplane", "Jet"), "Lamp__c": ("Lamp", "Lamp")}
    assert {it.category for it in folder.list_items(tmp_path / "classes")} == {"Jet", "Biplane", "Lamp"}
    for rel in ("Jet/a.obj", "Quadruped/q.obj", "RoundTable/t.obj"):  # infomr's layout: its map without asking
        write_obj(tmp_path / "infomr" / rel, *tri)
    assert sorted(it.category for it in folder.list_items(tmp_path / "infomr")) == ["airplane", "animal", "table"]
    assert {it.category for it in folder.list_items(tmp_path / "classes", category_map="infomr")} == {"airplane", "Lamp"}
    for name in ("cat0.obj", "dog1.obj"):  # flat, like TOSCA
        write_obj(tmp_path / "flat" / name, *tri)
    assert {it.category for it in folder.list_items(tmp_path / "flat")} == {"misc"}
    assert {it.category for it in folder.list_items(tmp_path / "flat", category="animal")} == {"animal"}
    assert {it.category for it in folder.list_items(tmp_path / "infomr", category="thing")} == {"thing"}


def test_prepare_folder_records_the_mapped_category_and_the_class(tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box((1, 0.5, 0.3))
    (tmp_path / "in" / "Jet").mkdir(parents=True)
    box.export(tmp_path / "in" / "Jet" / "j.obj")
    (tmp_path / "in" / "Jet" / "j.seg").write_text("0\n" * len(box.faces))
    code, err = run_inproc(capsys, "prepare", "folder", "--root", tmp_path / "in", "-o", tmp_path / "o", "--quiet",
                           "--category-map", "Jet=airplane")
    assert code == 0, err
    meta = json.loads((tmp_path / "o" / "shapes" / "Jet__j.json").read_text())["meta"]
    assert (meta["category"], meta["class"]) == ("airplane", "Jet")


def test_timeout_fails_the_shape_with_its_reason_and_a_rerun_resumes(tmp_path, capsys):
    out = tmp_path / "t"
    base = ["prepare", "procedural", "--count", 2, "--handles", "sphere_mesh", "-o", out, "--quiet"]
    code, err = run_inproc(capsys, *base, "--timeout", 0.001)
    assert code == 2 and "timed out after 0.001 s" in err, err
    m = json.loads((out / "manifest.json").read_text())
    assert m["counts"]["failed"] == 2
    assert {f["reason"] for f in m["failures"]} == {"timed out after 0.001 s"}
    assert m["last_run"]["timeout"] == 0.001
    code, err = run_inproc(capsys, *base)  # the default limit (300 s): both are retried and done
    assert code == 0, err
    m = json.loads((out / "manifest.json").read_text())
    assert (m["counts"]["done"], m["counts"]["failed"]) == (2, 0)
    assert not list((out / "failed").iterdir())


def test_timeout_in_worker_processes(tmp_path):
    proc = run_cli("prepare", "procedural", "--count", 2, "--handles", "sphere_mesh", "-o", tmp_path / "w",
                   "--quiet", "--workers", 2, "--timeout", 0.001)
    assert_clean_failure(proc, "timed out after 0.001 s")
    assert proc.returncode == 2
    m = json.loads((tmp_path / "w" / "manifest.json").read_text())
    assert [f["reason"] for f in m["failures"]] == ["timed out after 0.001 s"] * 2


def bad_inputs(tmp_path: Path) -> list[tuple[list, list[str]]]:
    write_obj(tmp_path / "noseg" / "meshes" / "0001.obj", SQUARES_V, SQUARES_F)
    write_coseg(tmp_path / "short", "0001", SQUARES_V, SQUARES_F, SQUARES_ESEG[:9])
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no meshes here\n")
    write_obj(tmp_path / "one" / "Jet" / "a.obj", SQUARES_V, SQUARES_F)
    return [
        (["coseg", "--root", tmp_path / "noseg"], ["no seg/ folder"]),
        (["coseg", "--root", tmp_path / "short"], ["9 edge labels but the mesh has 10 edges"]),
        (["folder", "--root", tmp_path / "empty"], ["no mesh files"]),
        (["folder", "--root", tmp_path / "one", "--category-map", "Jet:airplane"], ["--category-map", "Jet:airplane"]),
        (["folder", "--root", tmp_path / "one", "--category", "a/b"], ["--category"]),
        (["folder", "--root", tmp_path / "one", "--category", "x", "--category-map", "infomr"], ["exclude"]),
        (["psb", "--root", tmp_path / "one", "--category", "animal"], ["folder source only"]),
        (["folder", "--root", tmp_path / "one", "--timeout", -1], ["--timeout"]),
    ]


def test_bad_inputs_get_one_line_and_exit_2(tmp_path, capsys):
    for k, (argv, needles) in enumerate(bad_inputs(tmp_path)):
        out = tmp_path / f"out{k}"
        code, err = run_inproc(capsys, "prepare", *argv, "-o", out, "--quiet")
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("shapehandles: error: "), (argv, err)
        assert all(n.lower() in lines[0].lower() for n in needles), (needles, lines[0])
        assert not (out / "shapes").exists() or not list((out / "shapes").iterdir())
