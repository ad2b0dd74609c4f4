"""The unsupervised parser presets: real training runs from points alone, their checkpoints, bad configs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_fixtures import TINY, make_dataset
from conftest import assert_clean_failure, run_cli

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.train import PRESETS, preset, run

torch.set_num_threads(1)


def rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def procedural(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("proc") / "data"
    p = run_cli("prepare", "procedural", "--count", "6", "--categories", "chair", "-o", out)
    assert p.returncode == 0, p.stderr
    return out


def test_presets_are_the_baselines_settings():
    for name, t in (("unsupervised-cuboid", "cuboid"), ("unsupervised-superquadric", "superquadric")):
        c = PRESETS[name]
        assert (c.model.kind, c.model.handle_type, c.model.num_handles, c.model.latent_dim) == ("parser", t, 20, 1024)
        assert (c.loss.objective, c.optim.schedule) == ("unsupervised", "joint")
    assert all(c.loss.objective == "supervised" for n, c in PRESETS.items() if not n.startswith("unsupervised"))


def test_train_command_runs_and_its_checkpoint_parses(procedural, tmp_path):
    out = tmp_path / "run"
    p = run_cli("train", "unsupervised-cuboid", "--data", procedural, "-o", out, "--iterations", "3",
                "--batch-size", "4", "--hidden", "32", "--latent-dim", "32", "--num-points", "256", "--log-every", "1",
                "--no-progress")
    assert p.returncode == 0, p.stderr
    log = rows(out)
    assert len(log) == 6 and {"points_to_primitives", "primitives_to_points", "parsimony"} <= set(log[0])
    assert all(np.isfinite(r["loss"]) for r in log)
    shape = sorted((procedural / "shapes").glob("*.points.npy"))[0]
    q = run_cli("parse", shape, "--checkpoint", out, "-o", tmp_path / "parsed.json")
    assert q.returncode == 0, q.stderr
    hs = load_handles(tmp_path / "parsed.json")
    assert hs.type == "cuboid" and hs.params.shape == (20, 12) and np.isfinite(hs.params).all()


def test_superquadrics_train_on_a_cuboid_dataset_and_the_loss_falls(tmp_path):
    """Any prepared dataset: only its points are used, whatever its handle type."""
    data = make_dataset(tmp_path / "toy")
    out = run(preset("unsupervised-superquadric", data=data, out=tmp_path / "r", **{**TINY, "iterations": 30}),
              progress=False)
    log = rows(out)
    assert len(log) == 60
    first, last = log[0]["loss"], np.mean([r["loss"] for r in log[-5:]])
    assert last < 0.5 * first, (first, last)


@pytest.mark.parametrize("bad,needle", [
    ({"samples_per_face": 0}, "--samples-per-face"),
    ({"parsimony": -1.0}, "--parsimony"),
    ({"parsimony": float("nan")}, "--parsimony"),
    ({"handle_type": "sphere_triangle"}, "cuboid or superquadric"),
    ({"kind": "autoencoder"}, "parsers only"),
    ({"objective": "guess"}, "--objective"),
])
def test_bad_config_values_are_one_clear_error(bad, needle):
    with pytest.raises(ShapeHandlesError, match=needle):
        preset("unsupervised-cuboid", **bad)


def test_bad_values_on_the_command_line_are_one_line(tmp_path):
    data = make_dataset(tmp_path / "toy")
    p = run_cli("train", "unsupervised-superquadric", "--data", data, "-o", tmp_path / "o", "--samples-per-face", "0")
    assert_clean_failure(p, "--samples-per-face")
    assert not (tmp_path / "o").exists()
