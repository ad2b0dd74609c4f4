"""Dataset preparation: records, manifest, resume after SIGKILL, failures, shards, workers."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from conftest import assert_clean_failure, run_cli
from shapehandles.cli.main import main as cli_main
from shapehandles.data.prepare import RecordSettings, prepare
from shapehandles.data.sources import folder, procedural
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles


def records(out):
    """Every finished record's files (no temporaries) -> bytes."""
    shapes = out / "shapes"
    return {p.name: p.read_bytes() for p in sorted(shapes.iterdir()) if not p.name.startswith(".")}


def test_records_and_manifest(tmp_path):
    out = tmp_path / "ds"
    m = prepare(procedural.list_items(8, seed=1), RecordSettings("procedural", points=256, seed=1), out, progress=False)
    assert m["counts"] == {"total": 8, "done": 8, "failed": 0, "pending": 0, "handles": m["counts"]["handles"]}
    assert m["settings"]["points"] == 256 and m["handle_type"] == "cuboid"
    assert sum(m["by_split"].values()) == 8 and set(m["by_category"]) == {"chair", "table", "airplane", "animal"}
    assert json.loads((out / "manifest.json").read_text()) == m
    for it in procedural.list_items(8, seed=1):
        hs = load_handles(out / "shapes" / f"{it.id}.json")
        pts = np.load(out / "shapes" / f"{it.id}.points.npy")
        assert pts.dtype == np.float32 and pts.shape == (256, 3)
        assert np.linalg.norm(pts, axis=1).max() <= 1 + 1e-5
        assert hs.type == "cuboid" and 0 < len(hs) <= 30 and hs.frame is not None
        assert {k: hs.meta[k] for k in ("id", "category", "source")} == {"id": it.id, "category": it.category,
                                                                          "source": "procedural"}
        assert hs.meta["split"] in ("train", "val", "test") and hs.meta["split_rule"].startswith("seeded")
        # the boxes cover the point cloud (each point inside or on some box)
        inside = hs.handle_type.signed_distance(torch.as_tensor(pts, dtype=torch.float64)[None],
                                                torch.as_tensor(hs.params)[:, None]).min(0).values
        assert float(inside.max()) < 1e-6


def test_resume_after_sigkill_gives_the_same_records(tmp_path):
    count = 40
    ref = tmp_path / "ref"
    prepare(procedural.list_items(count, seed=0), RecordSettings("procedural"), ref, progress=False)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "shapehandles.cli.main", "prepare", "procedural", "-o", str(out),
           "--count", str(count), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        done = list((out / "shapes").glob("procedural_*.json")) if (out / "shapes").is_dir() else []
        if len(done) >= 3:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    half = [p for p in (out / "shapes").glob("*.json") if not p.name.startswith(".")]
    assert 3 <= len(half) < count, "the run must be killed half-way for this test to mean anything"
    assert not (out / "manifest.json").exists()
    rerun = run_cli("prepare", "procedural", "-o", out, "--count", count, "--quiet")
    assert rerun.returncode == 0, rerun.stderr
    m = json.loads((out / "manifest.json").read_text())
    assert m["counts"]["done"] == count and m["last_run"]["processed"] == count - len(half)
    assert records(out) == records(ref)


def _folder_with_bad_files(d):
    d.mkdir()
    trimesh.creation.box(extents=(1, 2, 3)).export(d / "good.obj")
    (d / "good.seg").write_text("\n".join(["0"] * 6 + ["1"] * 6))
    trimesh.creation.box().export(d / "noseg.obj")
    (d / "random.obj").write_bytes(os.urandom(4000))
    (d / "sub").mkdir()
    (d / "sub" / "nan.off").write_text("OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n")


def test_bad_files_land_in_failures_and_are_retried(tmp_path):
    src = tmp_path / "meshes"
    _folder_with_bad_files(src)
    out = tmp_path / "ds"
    m = prepare(folder.list_items(src), RecordSettings("folder", points=64), out, progress=False)
    assert m["counts"]["done"] == 1 and m["counts"]["failed"] == 3
    reasons = {f["id"]: f["reason"] for f in m["failures"]}
    assert set(reasons) == {"noseg", "random", "sub__nan"}
    assert "segmentation" in reasons["noseg"] and "noseg.obj" in reasons["noseg"]
    assert "random.obj" in reasons["random"] and "NaN" in reasons["sub__nan"]
    assert all("\n" not in r for r in reasons.values())
    # fix one file: the rerun retries the failed shapes only
    (src / "noseg.seg").write_text("\n".join(["3"] * 12))
    m = prepare(folder.list_items(src), RecordSettings("folder", points=64), out, progress=False)
    assert m["counts"]["done"] == 2 and m["counts"]["failed"] == 2 and m["last_run"]["processed"] == 3
    assert not (out / "failed" / "noseg.json").exists()
    # sphere-meshes need no segmentation; a different setting is refused, not mixed in
    with pytest.raises(ShapeHandlesError, match="handles='cuboid'"):
        prepare(folder.list_items(src), RecordSettings("folder", points=64, handles="sphere_mesh"), out, progress=False)


def test_a_relative_root_is_recorded_as_an_absolute_source_path(tmp_path, monkeypatch):
    """Benchmarks that score against the meshes run from another folder than prepare did."""
    _folder_with_bad_files(tmp_path / "meshes")
    monkeypatch.chdir(tmp_path)
    prepare(folder.list_items(Path("meshes")), RecordSettings("folder", points=64), tmp_path / "ds", progress=False)
    meta = json.loads((tmp_path / "ds" / "shapes" / "good.json").read_text())["meta"]
    assert meta["source_path"] == str(tmp_path / "meshes" / "good.obj")


def test_shards_and_workers_give_the_same_records(tmp_path):
    items = procedural.list_items(10, seed=2)
    settings = RecordSettings("procedural", points=128, seed=2)
    a, b = tmp_path / "sharded", tmp_path / "pool"
    m0 = prepare(items, settings, a, shard=(0, 3), progress=False)
    assert m0["counts"]["done"] == 4 and m0["counts"]["pending"] == 6
    prepare(items, settings, a, shard=(2, 3), progress=False)
    m = prepare(items, settings, a, shard=(1, 3), progress=False)
    assert m["counts"]["done"] == 10 and m["last_run"]["shard"] == "1/3"
    prepare(items, settings, b, workers=2, progress=False)
    assert records(a) == records(b)
    with pytest.raises(ShapeHandlesError, match="--shard"):
        prepare(items, settings, a, shard=(3, 3), progress=False)


def test_prepare_command_fails_cleanly(tmp_path):
    assert_clean_failure(run_cli("prepare", "procedural", "-o", tmp_path / "a", "--shard", "x"), "--shard")
    assert_clean_failure(run_cli("prepare", "psb", "--root", tmp_path / "nope", "-o", tmp_path / "b"), "nope")
    assert_clean_failure(run_cli("prepare", "shapenet", "--root", tmp_path, "-o", tmp_path / "c"), "sphere_mesh")
    assert_clean_failure(run_cli("prepare", "folder", "-o", tmp_path / "d"), "--root")
    assert_clean_failure(run_cli("prepare", "grass", "-o", tmp_path / "e", "--split-parts", "0.5"), "grass gives its boxes")


def test_sphere_mesh_supervision(tmp_path):
    try:
        from shapehandles.data.spheremesh import compute_sphere_mesh  # noqa: F401
    except ImportError as e:
        pytest.skip(f"sphere-mesh module not importable: {e}")
    out = tmp_path / "sm"
    items = procedural.list_items(1, seed=0)  # one chair
    m = prepare(items, RecordSettings("procedural", handles="sphere_mesh", points=64), out, progress=False)
    if m["counts"]["failed"] and "ModuleNotFoundError" in m["failures"][0]["reason"]:
        pytest.skip(f"sphere-mesh module incomplete: {m['failures'][0]['reason']}")
    assert m["counts"]["done"] == 1 and m["handle_type"] == "sphere_triangle"
    hs = load_handles(out / "shapes" / f"{items[0].id}.json")
    assert hs.type == "sphere_triangle" and len(hs) > 0
    assert 10 <= hs.meta["num_spheres"] <= 40 and "hausdorff" in hs.meta
    # a tighter bound (prepare --hausdorff) goes on adding spheres where the paper's stops
    prepare(items, RecordSettings("procedural", handles="sphere_mesh", points=64, hausdorff=0.05), tmp_path / "fine", progress=False)
    fine = load_handles(tmp_path / "fine" / "shapes" / f"{items[0].id}.json")
    assert fine.meta["num_spheres"] > hs.meta["num_spheres"] and fine.meta["hausdorff"] < hs.meta["hausdorff"]


@pytest.mark.parametrize("args, needle", [
    (["--shard", "3/2"], "--shard"),
    (["--shard", "5/8", "--count", "3"], "selects none"),
    (["--workers", "0"], "--workers"),
    (["--points", "0"], "--points"),
    (["--count", "0"], "--count"),
    (["--limit", "0"], "no shapes"),
    (["--categories", "spaceship"], "spaceship"),
    (["--split-parts", "1"], "--split-parts must be in [0, 1)"),
    (["--split-parts", "0.6", "--handles", "sphere_mesh"], "sphere-meshes have no parts"),
    (["--hausdorff", "0", "--handles", "sphere_mesh"], "--hausdorff must be > 0"),
    (["--max-spheres", "5", "--handles", "sphere_mesh"], "--max-spheres at least 10"),
    (["--hausdorff", "0.1"], "use them with --handles sphere_mesh"),
])
def test_refused_arguments_create_nothing(tmp_path, capsys, args, needle):
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as e:
        cli_main(["prepare", "procedural", "-o", str(out), "--quiet", *args])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_a_folder_with_other_settings_is_refused_untouched(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "settings.json").write_text(json.dumps({**dataclasses.asdict(RecordSettings("procedural")), "points": 64}))
    assert_clean_failure(run_cli("prepare", "procedural", "-o", out, "--count", "2"), "points=64")
    assert sorted(p.name for p in out.iterdir()) == ["settings.json"]


def test_prepare_fails_when_no_shape_could_be_prepared(tmp_path):
    src = tmp_path / "meshes"
    src.mkdir()
    for name in ("a.obj", "b.off"):
        (src / name).write_bytes(os.urandom(3000))
    out = tmp_path / "ds"
    proc = run_cli("prepare", "folder", "--root", src, "-o", out, "--handles", "sphere_mesh", "--quiet")
    assert_clean_failure(proc, "no shape could be prepared", "2 failed", str(out / "manifest.json"))
    m = json.loads((out / "manifest.json").read_text())
    assert m["counts"]["done"] == 0 and m["counts"]["failed"] == 2  # the reasons stay on disk
    # one shape that works is enough for success (the failed one is reported, the run goes on)
    trimesh.creation.box().export(src / "c.obj")
    ok = run_cli("prepare", "folder", "--root", src, "-o", out, "--handles", "sphere_mesh", "--quiet")
    assert ok.returncode == 0, ok.stderr
