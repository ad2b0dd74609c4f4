"""The model config and checkpoint format 2: nested configs, version-1 files, inference without training code.

``fixtures/checkpoint_v1_parser.safetensors`` was written by the code before the change (commit
8a8dc7a); ``checkpoint_v1_parser.expected.json`` holds what it parsed then.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_fixtures import make_dataset
from conftest import assert_clean_failure, run_cli
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from shapehandles.inference import load_checkpoint
from shapehandles.models import ModelConfig, build_model
from shapehandles.models import checkpoint as ckpt_file
from shapehandles.train import PRESETS, TrainConfig, preset
from shapehandles.train import checkpoint as ckpt_io

FIXTURES = Path(__file__).parent / "fixtures"
V1 = FIXTURES / "checkpoint_v1_parser.safetensors"
EXPECTED = json.loads((FIXTURES / "checkpoint_v1_parser.expected.json").read_text())
# The flags that give the fixture's config (the rest are the cuboid-parse preset's).
V1_FLAGS = ["--num-handles", "4", "--latent-dim", "16", "--hidden", "16", "--num-points", "64",
            "--iterations", "3", "--batch-size", "4", "--checkpoint-every", "3", "--log-every", "1"]


def v1_meta() -> dict[str, str]:
    with safe_open(str(V1), framework="pt") as f:
        return f.metadata()


def test_version_1_checkpoint_parses_as_before():
    m = load_checkpoint(V1, device="cpu")
    assert (m.kind, m.num_handles, m.latent_dim, m.config.num_points, m.preset) == ("parser", 4, 16, 64, "cuboid-parse")
    hs = m.parse_points(np.random.default_rng(0).uniform(-1, 1, (64, 3)), seed=0)
    np.testing.assert_allclose(hs.params, EXPECTED["params"], atol=1e-6)
    np.testing.assert_allclose(hs.existence, EXPECTED["existence"], atol=1e-6)


def test_version_1_config_reads_as_the_nested_one():
    ck = ckpt_io.load(V1)
    c = ck.config
    assert (c.model.num_handles, c.model.latent_dim, c.optim.batch_size, c.loss.backend) == (4, 16, 4, "fused")
    flat = json.loads(v1_meta()["config"])
    newer = ("backend", "augment_rotate", "augment_mirror", "coverage", "objective", "parsimony", "samples_per_face",
             "vae_regulariser", "prior_components", "prior_rank", "lr_decay", "init")  # fields added since; augmentation reads as off
    assert not c.augment_rotate and not c.augment_mirror and c.loss.coverage == "paper"
    assert {k: v for k, v in c.flat().items() if k not in newer} == {  # one --data folder then, a list now
        **{k: v for k, v in flat.items() if k != "fused_loss"}, "data": [flat["data"]]}
    flat.update(fused_loss=False)
    del flat["precision"]  # configs from before mixed precision trained in fp32
    old = TrainConfig.from_json(flat)
    assert (old.loss.backend, old.precision) == ("auto", "fp32")


def test_version_2_round_trips(tmp_path):
    cfg = preset("cuboid-vae", num_handles=5, latent_dim=8, hidden=8, lr=3e-4, backend="numba", seed=3)
    model = build_model(cfg.model, cfg.seed)
    path = ckpt_io.save(tmp_path / ckpt_io.FILENAME, cfg, ckpt_io.TrainState(complete=True), model, None)
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    assert meta["format"] == "shapehandles-checkpoint/2"
    written = json.loads(meta["config"])
    assert written["model"]["num_handles"] == 5 and written["loss"]["backend"] == "numba"
    assert ckpt_io.load(path).config == cfg
    m = load_checkpoint(tmp_path, device="cpu")
    assert m.config == cfg.model and m.preset == "cuboid-vae"
    for k, v in model.state_dict().items():
        assert torch.equal(m.model.state_dict()[k], v), k


def test_flat_overrides_reach_their_section_and_copy_the_preset():
    cfg = preset("cuboid-ae", num_handles=7, lr=0.5, probes_per_axis=3, data=Path("d"))
    assert (cfg.model.num_handles, cfg.optim.lr, cfg.loss.probes_per_axis, cfg.data) == (7, 0.5, 3, (Path("d"),))
    assert PRESETS["cuboid-ae"].model.num_handles == 30 and cfg.model is not PRESETS["cuboid-ae"].model
    with pytest.raises(Exception, match="unknown config field 'fused_loss'"):
        preset("cuboid-ae", fused_loss=True)


def test_build_model_gives_the_weights_of_before():
    """Golden numbers from the code before the change (``train.loop.build_model``, seed 7)."""
    sd = build_model(ModelConfig("vae", "cuboid", 4, 16, 16), seed=7).state_dict()
    assert sd["encoder.features.0.weight"].flatten()[:3].tolist() == [
        0.020162537693977356, -0.17389605939388275, 0.09192091226577759]
    total = sum(float(v.double().abs().sum()) for k, v in sd.items() if v.is_floating_point() and "prior." not in k)
    assert total == pytest.approx(1716.7799805199793, rel=1e-12)
    assert int(sd["prior.fitted"]) == 0  # the VAE's prior (added since) starts unfitted: N(0, I)


@pytest.fixture()
def v1_run(tmp_path) -> tuple[Path, Path]:
    """A run folder holding the version-1 checkpoint, rewound to stage 2's first iteration, and its data."""
    data = make_dataset(tmp_path / "data")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    meta = v1_meta()
    state = json.loads(meta["state"])
    state.update(iteration=1, step=4, complete=False)
    save_file(load_file(str(V1)), str(run_dir / ckpt_io.FILENAME), metadata={**meta, "state": json.dumps(state)})
    return data, run_dir


def test_resuming_a_version_1_run_folder_continues_it(v1_run):
    data, run_dir = v1_run
    p = run_cli("train", "cuboid-parse", "--data", data, "-o", run_dir, "--resume", "--no-progress",
                "--backend", "fused", *V1_FLAGS)
    assert p.returncode == 0, p.stderr
    ck = ckpt_io.load(run_dir)
    assert ck.state.complete and ck.state.step == 6 and ck.config.loss.backend == "fused"
    with safe_open(str(run_dir / ckpt_io.FILENAME), framework="pt") as f:
        assert f.metadata()["format"] == ckpt_file.FORMAT
    assert [json.loads(r)["step"] for r in (run_dir / "metrics.jsonl").read_text().splitlines()] == [5, 6]


def test_resuming_a_version_1_run_with_another_backend_is_one_line(v1_run):
    data, run_dir = v1_run
    p = run_cli("train", "cuboid-parse", "--data", data, "-o", run_dir, "--resume", *V1_FLAGS)
    assert p.returncode == 2
    assert_clean_failure(p, "does not match this run's config", "backend='fused' (run: 'auto')")


# Loads a checkpoint and parses through the library and the parse command, then reports which
# shapehandles.train modules got imported (the last line of stdout).
_PROBE = """
import json, sys
import shapehandles.apps.generate, shapehandles.apps.latent, shapehandles.apps.optimise, shapehandles.apps.outputs
import shapehandles.editor.app, shapehandles.editor.jobs
from shapehandles.cli.main import main
from shapehandles.inference import load_checkpoint
load_checkpoint(sys.argv[1]).parse_points(__import__("numpy").random.default_rng(0).uniform(-1, 1, (64, 3)))
try:
    main(["parse", *sys.argv[2:]])
    code = 0
except SystemExit as e:
    code = e.code or 0
print(json.dumps({"code": code, "train": sorted(m for m in sys.modules if m.startswith("shapehandles.train"))}))
"""


def test_inference_apps_editor_and_parse_import_no_training_code(tmp_path):
    pts = tmp_path / "points.npy"
    np.save(pts, np.random.default_rng(1).uniform(-1, 1, (200, 3)))
    out = tmp_path / "parsed.json"
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(V1), str(pts), "--checkpoint", str(V1), "-o", str(out)],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.stdout.strip(), proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"code": 0, "train": []}
    assert out.exists()


def test_a_checkpoint_of_an_unknown_version_is_one_line(tmp_path):
    p = tmp_path / "v9.safetensors"
    shutil.copy(V1, p)
    save_file(load_file(str(p)), str(p), metadata={**v1_meta(), "format": "shapehandles-checkpoint/9"})
    np.save(tmp_path / "x.npy", np.zeros((32, 3)))
    proc = run_cli("parse", tmp_path / "x.npy", "--checkpoint", p, "-o", tmp_path / "o.json")
    assert_clean_failure(proc, "not a shapehandles checkpoint", "shapehandles-checkpoint/9")
    assert not (tmp_path / "o.json").exists()
