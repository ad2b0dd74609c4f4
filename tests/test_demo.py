"""The demo end to end on a tiny schedule: every promised artefact is written and usable; its
background training dies with it, and its failure is one clear line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _processes import alive, children, live_processes, wait_until
from conftest import assert_clean_failure, run_cli
from PIL import Image

from shapehandles.apps.demo.background import background_training
from shapehandles.apps.demo.config import DemoConfig
from shapehandles.apps.demo.pipeline import run
from shapehandles.data.prepare import list_source
from shapehandles.data.sources import procedural
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.inference import load_checkpoint
from shapehandles.train import preset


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
