"""The demo end to end on a tiny schedule: every promised artefact is written and usable; its
background training dies with it, and its failure is one clear line."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
import tyro
from _processes import alive, children, live_processes, wait_until
from conftest import assert_clean_failure, data_root, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from shapehandles.apps.demo.background import background_training
from shapehandles.apps.demo.config import QUICK, DemoConfig
from shapehandles.apps.demo.pipeline import _print_shipped, run, shipped_step
from shapehandles.apps.demo.shipped import card_held_out, card_source, choose_targets
from shapehandles.apps.refine import RefineSettings
from shapehandles.data.prepare import list_source
from shapehandles.data.sources import procedural
from shapehandles.data.sources.base import seeded_split
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.inference import load_checkpoint
from shapehandles.pretrained import shipped
from shapehandles.train import preset

COSEG = data_root() / "coseg_chairs"


def test_demo_writes_everything_it_promises(tmp_path, capsys):
    out = tmp_path / "demo"
    cfg = DemoConfig(out, quick=True, shapes=16, vae_iterations=4, parser_iterations=3, sphere_meshes=1, device="cpu")
    summary = run(cfg)
    printed = capsys.readouterr().out
    assert "shapehandles editor" in printed and str(out) in printed
    assert json.loads((out / "summary.json").read_text())["schedule"]["shapes"] == 16
    for name in ("samples", "interpolation", "completion", "editing", "parses", "sphere_meshes", "overview"):
        img = Image.open(out / "figures" / f"{name}.png")
        assert img.size[0] > 200 and img.size[1] > 150
        assert len(np.unique(np.asarray(img.convert("L")))) > 10, f"{name}.png looks blank"
    for ckpt, kind in ((summary["checkpoints"]["vae"], "vae"), (summary["checkpoints"]["parser"], "parser")):
        assert load_checkpoint(ckpt, device="cpu").kind == kind
    report = json.loads((out / "eval" / "parser.json").read_text())
    assert report["categories"]["all"]["n"] >= 1 and 0.0 <= report["categories"]["all"]["iou"] <= 1.0
    assert (out / "eval" / "parser.md").is_file()
    assert load_handles(out / "editing" / "original.json").type == "cuboid"
    # the edit's result is named like the edit command's output (result.json, result.glb)
    assert load_handles(out / "editing" / "result.json").type == "cuboid"
    assert not list((out / "editing").glob("result_*"))
    assert list((out / "exports").glob("*.glb")) or not any(
        load_handles(p).num_existing for p in (out / "parses").glob("*.json"))
    assert len(list((out / "samples").glob("*.json"))) == 16
    _assert_shipped_step(out, summary, json.loads((out / "summary.json").read_text())["shipped"])


def _assert_shipped_step(out: Path, summary: dict, recorded: dict) -> None:
    """Step 4's figure, a parse and a refined parse per (mesh, shipped model), and what the summary records."""
    img = Image.open(out / "figures" / "shipped_parses.png")
    assert img.size[0] > 600 and img.size[1] > 250
    assert len(np.unique(np.asarray(img.convert("L")))) > 10, "shipped_parses.png looks blank"
    assert summary["figures"]["shipped parsers' parses"] == str(out / "figures" / "shipped_parses.png")
    meshes = {Path(r["mesh"]) for r in recorded["rows"]}
    assert 1 <= len(meshes) <= 2, "--quick parses at most 2 meshes in all"
    for m in shipped():
        for mesh in (p for p in meshes if any(r["mesh"] == str(p) and r["model"] == m.name for r in recorded["rows"])):
            for suffix in (".json", ".refined.json"):
                assert load_handles(out / "shipped" / m.name / f"{mesh.stem}{suffix}").meta["model"] == m.name
    parsed = {r["category"] for r in recorded["rows"]}  # --quick's 2 meshes cover at most 2 categories
    assert {r["model"] for r in recorded["rows"]} == {m.name for m in shipped() if m.card["category"] in parsed}
    for name, means in recorded["models"].items():
        rows = [r for r in recorded["rows"] if r["model"] == name]
        assert means["parse_iou"] == pytest.approx(np.mean([r["parse"]["iou"] for r in rows]))
        assert 0.0 <= means["parse_iou"] <= 1.0 and 0.0 <= means["refined_iou"] <= 1.0
        assert means["refine_steps"] == RefineSettings().steps
    real = COSEG.is_dir()
    assert recorded["meshes"] == ("real" if real else "procedural")
    assert all(r["real"] is real for r in recorded["rows"])


def test_without_real_data_the_shipped_parsers_parse_procedural_meshes_and_say_so(tmp_path, monkeypatch, capsys):
    """On a fresh machine the demo's own held-out procedural chair stands in, labelled as not real."""
    empty = tmp_path / "no_data"
    empty.mkdir()
    monkeypatch.setenv("SHAPEHANDLES_DATA", str(empty))
    out = tmp_path / "demo"
    chair = next(it for it in procedural.list_items(8, 0) if it.category == "chair")
    mesh = procedural.load(chair).mesh
    gt = out / "eval" / "gt" / f"{chair.id}.obj"
    gt.parent.mkdir(parents=True)
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(gt, file_type="obj")
    cfg = DemoConfig(out, quick=True)
    result, pics = shipped_step(cfg, cfg.schedule(), {"chair": [gt]}, out)
    said = capsys.readouterr().err
    assert result["meshes"] == "procedural" and result["data_root"] == str(empty)
    assert "1 held-out procedural meshes" in said and f"not found at {empty}" in said, said
    assert all(not r["real"] and r["mesh"] == str(gt) for r in result["rows"])
    for m in (m for m in shipped() if m.card["category"] == "chair"):
        assert (out / "shipped" / m.name / f"{chair.id}.refined.json").is_file()
    _print_shipped(result)
    printed = capsys.readouterr().out
    assert "procedural (not real) meshes" in printed and f"real data were not found at {empty}" in printed, printed
    assert pics["shipped parsers' parses"].is_file()


def test_no_shipped_skips_the_step(tmp_path, capsys):
    cfg = tyro.cli(DemoConfig, args=["--no-shipped", "-o", str(tmp_path)])
    assert cfg.shipped is False and DemoConfig().shipped is True
    assert shipped_step(cfg, cfg.schedule(), {}, tmp_path) == (None, {})
    assert "skipped" in capsys.readouterr().err and not (tmp_path / "shipped").exists()


@given(per_category=st.integers(0, 3), total=st.integers(0, 5), sizes=st.lists(st.integers(0, 4), min_size=1, max_size=3))
@settings(max_examples=30, deadline=None)
def test_the_stand_in_meshes_share_the_total_round_robin(tmp_path_factory, per_category, total, sizes):
    """Without data: at most ``per_category`` meshes of a category and ``total`` in all, every category first once."""
    empty = tmp_path_factory.mktemp("no_data")
    cats = [f"c{k}" for k in range(len(sizes))]
    models = [SimpleNamespace(card={"category": c, "command": "shapehandles prepare coseg -o X"}) for c in cats]
    demo = {c: [empty / f"{c}_{i}.obj" for i in range(n)] for c, n in zip(cats, sizes)}
    sched = dataclasses.replace(QUICK, shipped_per_category=per_category, shipped_meshes=total)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SHAPEHANDLES_DATA", str(empty))
        targets, notes = choose_targets(models, demo, False, sched)
    got = {c: [t.path for t in targets if t.category == c] for c in cats}
    assert len(targets) == min(total, sum(min(n, per_category) for n in sizes))
    assert all(got[c] == demo[c][: len(got[c])] and len(got[c]) <= per_category for c in cats)
    if total >= len(cats):
        assert all(got[c] for c, n in zip(cats, sizes) if n and per_category)
    assert all(n["data_missing"] for n in notes.values())


def test_a_card_names_its_source_and_up_axis():
    assert card_source({"command": "shapehandles prepare coseg -o COSEG && shapehandles train x"}) == ("coseg", "y")
    assert card_source({"command": "shapehandles prepare psb --up=-z -o P"}) == ("psb", "-z")
    assert card_source({"command": "shapehandles train x --data D"}) == (None, "y")


def test_a_card_prepared_from_a_folder_is_skipped_and_says_why():
    """``prepare folder`` data have no default place, so the demo does not guess (nor claim they are missing)."""
    card = {"name": "m", "category": "animal", "command": "shapehandles prepare folder --root T --up z -o T"}
    model = type("M", (), {"card": card, "name": "m"})()
    targets, notes = choose_targets([model], {"animal": [Path("x.obj")]}, False, DemoConfig(quick=True).schedule())
    assert targets == [] and notes["animal"]["meshes"] is None and "prepare folder" in notes["animal"]["what"]
    assert "data_missing" not in notes["animal"]


def test_a_card_held_out_field_finds_folder_data_under_the_data_root(tmp_path, monkeypatch):
    """``held_out`` says where ``prepare folder`` data lie: the test split of each entry in turn (one without
    data passed over), each mesh turned by its entry's ``--up``; never a training shape."""
    names = [f"pose{i}" for i in range(400) if seeded_split(f"pose{i}", 0) == "test"][:3]
    trained = next(f"pose{i}" for i in range(400) if seeded_split(f"pose{i}", 0) == "train")
    zoo = tmp_path / "data" / "zoo"
    zoo.mkdir(parents=True)
    for name in [*names, trained]:
        trimesh.creation.box().export(zoo / f"{name}.obj")
    monkeypatch.setenv("SHAPEHANDLES_DATA", str(tmp_path / "data"))
    card = {"name": "m", "category": "animal", "command": "shapehandles prepare folder --root Z --up z -o Z",
            "held_out": [{"source": "folder", "root": "absent", "category": "animal", "up": "x"},
                         {"source": "folder", "root": "zoo", "category": "animal", "up": "z"}]}
    model = SimpleNamespace(card=card, name="m")
    targets, notes = choose_targets([model], {}, False, DemoConfig().schedule())
    assert len(targets) == DemoConfig().schedule().shipped_per_category == 2
    assert {t.path.stem for t in targets} <= set(names) and all(t.up == "z" and t.real for t in targets)
    assert notes["animal"]["meshes"] == "real" and "zoo (--up z)" in notes["animal"]["what"]
    card["held_out"] = card["held_out"][:1]  # only absent data: the demo's stand-ins, said so
    targets, notes = choose_targets([model], {"animal": [zoo / f"{trained}.obj"]}, False, DemoConfig().schedule())
    assert [t.real for t in targets] == [False] and notes["animal"]["data_missing"]


@pytest.mark.parametrize("bad", [[], [{"root": "x"}], [{"source": "folder"}], [{"source": "psb", "split": "all"}], "psb"])
def test_a_bad_held_out_field_is_one_clear_line(bad):
    with pytest.raises(ShapeHandlesError, match="held_out must be a list"):
        card_held_out({"name": "m", "held_out": bad})
    assert card_held_out({"name": "m"}) is None


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the child")
def test_the_background_training_dies_with_the_demo(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "shapehandles.cli.main", "demo", "-o", str(out), "--quick", "--shapes", "8",
           "--sphere-meshes", "0", "--vae-iterations", "5000", "--parser-iterations", "5000", "--device", "cpu"]
    demo = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    trainer = lambda: children(demo.pid, "multiprocessing.spawn")  # noqa: E731 - the spawned VAE training
    found = []
    try:
        assert wait_until(lambda: trainer() or demo.poll() is not None, 180)
        assert demo.poll() is None, "the demo must still be training for this test to mean anything"
        found = trainer()
        time.sleep(1.0)
        os.kill(demo.pid, signal.SIGKILL)
        demo.wait(30)
        assert wait_until(lambda: not any(alive(p) for p in found), 10.0), "the VAE training outlived the demo"
    finally:
        for pid in [p for p in found if alive(p)] + live_processes(str(out)):
            os.kill(pid, signal.SIGKILL)


def test_a_failed_background_training_is_one_clear_line(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with background_training(preset("cuboid-vae", data=tmp_path / "no_data", out=run_dir, device="cpu"), 1) as vae:
        vae.wait(120)
        assert not vae.running()
    with pytest.raises(ShapeHandlesError) as e:
        vae.check("VAE training")
    msg = str(e.value)
    assert msg.startswith("VAE training failed: shapehandles: error: ") and "no_data" in msg, msg
    assert msg.endswith(f"(log: {run_dir / 'train.log'})") and "\n" not in msg, msg


def test_a_background_training_stops_like_on_ctrl_c(tmp_path):
    """Stopping it (the demo's Ctrl-C, SIGTERM or failed parser run) ends it cleanly, its log saying so."""
    data, run_dir = tmp_path / "data", tmp_path / "run"
    assert run_cli("prepare", "procedural", "-o", data, "--count", "8", "--points", "64", "--quiet").returncode == 0
    run_dir.mkdir()
    cfg = preset("cuboid-vae", data=data, out=run_dir, iterations=100_000, device="cpu", batch_size=4, log_every=1)
    with background_training(cfg, 1) as vae:
        assert wait_until(lambda: (run_dir / "metrics.jsonl").is_file() or not vae.running(), 120)
        assert vae.running(), (run_dir / "train.log").read_text()
    assert vae.process.exitcode == 130
    assert (run_dir / "train.log").read_text().strip().splitlines()[-1] == "shapehandles: error: interrupted"


def test_the_demo_lists_a_source_like_prepare(tmp_path):
    assert [it.id for it in list_source("procedural", count=12, seed=3)[1]] == [
        it.id for it in procedural.list_items(12, 3)]
    missing = tmp_path / "no_psb"
    demo = run_cli("demo", "--quick", "--source", "psb", "--root", missing, "-o", tmp_path / "demo")
    prep = run_cli("prepare", "psb", "--root", missing, "-o", tmp_path / "prep")
    assert_clean_failure(prep, str(missing))
    assert demo.returncode == 2 and "Traceback" not in demo.stderr, demo.stderr
    assert demo.stderr.splitlines()[-1] == prep.stderr.strip(), "one listing, one error"


def test_a_schedule_count_below_its_minimum_names_the_minimum():
    with pytest.raises(ShapeHandlesError, match="--sphere-meshes must be at least 0, got -1"):
        DemoConfig(sphere_meshes=-1).schedule()
    with pytest.raises(ShapeHandlesError, match="--shapes must be at least 1, got 0"):
        DemoConfig(shapes=0).schedule()
