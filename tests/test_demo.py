"""The demo end to end on a tiny schedule: every promised artefact is written and usable; its
background training dies with it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _processes import live_processes, wait_until
from PIL import Image

from shapehandles.demo import DemoConfig, run
from shapehandles.handle_file import load_handles
from shapehandles.inference import load_checkpoint


def test_demo_writes_everything_it_promises(tmp_path, capsys):
    out = tmp_path / "demo"
    cfg = DemoConfig(out, quick=True, shapes=16, vae_iterations=4, parser_iterations=3, sphere_meshes=1, device="cpu")
    summary = run(cfg)
    printed = capsys.readouterr().out
    assert "shapehandles editor" in printed and str(out) in printed
    assert json.loads((out / "summary.json").read_text())["schedule"]["shapes"] == 16
    for name in ("samples", "interpolation", "completion", "editing", "parses", "sphere_meshes"):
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
        (load_handles(p).existence > 0.5).any() for p in (out / "parses").glob("*.json"))
    assert len(list((out / "samples").glob("*.json"))) == 16


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the child")
def test_the_background_training_dies_with_the_demo(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "shapehandles.cli.main", "demo", "-o", str(out), "--quick", "--shapes", "8",
           "--sphere-meshes", "0", "--vae-iterations", "5000", "--parser-iterations", "5000", "--device", "cpu"]
    demo = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    vae = str(out / "runs" / "vae")
    try:
        assert wait_until(lambda: any(p != demo.pid for p in live_processes(vae)) or demo.poll() is not None, 180)
        assert demo.poll() is None, "the demo must still be training for this test to mean anything"
        time.sleep(1.0)
        os.kill(demo.pid, signal.SIGKILL)
        demo.wait(30)
        assert wait_until(lambda: not live_processes(vae), 10.0), "the VAE training outlived the demo"
    finally:
        for pid in live_processes(str(out)):
            os.kill(pid, signal.SIGKILL)
