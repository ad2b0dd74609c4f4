"""The inference API (load, parse, encode / decode, sample) and the parse command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_fixtures import TINY, make_dataset

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, load_handles
from shapehandles.inference import load_checkpoint
from shapehandles.train import preset, run

torch.set_num_threads(1)
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inf")
    data = make_dataset(root / "data")
    out = {"data": data}
    for name in ("cuboid-parse", "cuboid-vae"):
        out[name] = run(preset(name, data=data, out=root / name, **{**TINY, "iterations": 3}), progress=False)
    return out


@pytest.fixture(scope="module")
def points(runs) -> np.ndarray:
    return np.load(runs["data"] / "shapes" / "toy00.points.npy")


def test_loaded_model_describes_itself(runs):
    m = load_checkpoint(runs["cuboid-parse"])  # a run folder works as well as the file
    assert (m.kind, m.handle_type.name, m.num_handles, m.latent_dim) == ("parser", "cuboid", 8, 64)
    assert m.preset == "cuboid-parse" and not m.model.training
    v = load_checkpoint(runs["cuboid-vae"] / "checkpoint.safetensors")
    assert (v.kind, v.latent_dim) == ("vae", 64)


def test_parse_points_returns_a_handle_set_in_the_inputs_frame(runs, points):
    m = load_checkpoint(runs["cuboid-parse"])
    hs = m.parse_points(points, seed=3)
    assert isinstance(hs, HandleSet) and hs.params.shape == (8, 12) and hs.existence.shape == (8,)
    assert np.all((hs.existence >= 0) & (hs.existence <= 1))
    moved = m.parse_points(points * 2.5 + np.array([1.0, -2.0, 3.0]), seed=3)
    assert np.allclose(moved.params, hs.params, atol=1e-5)  # canonical frame: same handles
    assert np.isclose(moved.frame.scale, 2.5 * hs.frame.scale)
    assert np.allclose(moved.frame.center, 2.5 * hs.frame.center + [1.0, -2.0, 3.0])
    again = m.parse_points(points, seed=3)
    assert np.array_equal(again.params, hs.params)  # seeded resampling, eval mode


@pytest.mark.parametrize("pts,needle", [
    (np.zeros((5, 3)), "too few points"),
    (np.full((100, 3), np.nan), "NaN"),
    (np.zeros((100, 2)), "shape (N, 3)"),
])
def test_parse_points_rejects_bad_input(runs, pts, needle):
    with pytest.raises(ShapeHandlesError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        load_checkpoint(runs["cuboid-parse"]).parse_points(pts)


def test_encode_decode_round_trip_shapes(runs):
    m = load_checkpoint(runs["cuboid-vae"])
    sets = [load_handles(f) for f in sorted((runs["data"] / "shapes").glob("*.json"))]
    z = m.encode(sets)
    assert z.shape == (4, 64)
    single = m.encode([sets[1]])
    assert torch.allclose(single[0], z[1], atol=1e-5)  # eval mode: a code does not depend on the batch
    padded = HandleSet("cuboid", np.vstack([sets[1].params, sets[0].params]),
                       np.r_[np.ones(len(sets[1])), np.zeros(len(sets[0]))])
    assert torch.allclose(m.encode([padded])[0], z[1], atol=1e-5)  # non-existing handles are not encoded
    params, existence = m.decode(z)
    assert params.shape == (4, 8, 12) and existence.shape == (4, 8)
    decoded = m.decode_handlesets(z)
    assert len(decoded) == 4 and np.allclose(decoded[2].existence, existence[2].numpy())


def test_decode_is_differentiable_in_z(runs):
    m = load_checkpoint(runs["cuboid-vae"])
    z = torch.zeros(1, 64, requires_grad=True)
    params, existence = m.decode(z)
    (params[..., :3].sum() + existence.sum()).backward()
    assert z.grad is not None and z.grad.abs().sum() > 0


def test_sample_is_seeded(runs):
    m = load_checkpoint(runs["cuboid-vae"])
    a, b, c = m.sample(3, seed=1), m.sample(3, seed=1), m.sample(3, seed=2)
    assert len(a) == 3 and all(np.array_equal(x.params, y.params) for x, y in zip(a, b))
    assert not np.array_equal(a[0].params, c[0].params)


def test_kind_mismatches_are_clear(runs, points):
    p, v = load_checkpoint(runs["cuboid-parse"]), load_checkpoint(runs["cuboid-vae"])
    with pytest.raises(ShapeHandlesError, match="sampling needs a vae"):
        p.sample(2)
    with pytest.raises(ShapeHandlesError, match="encodes point clouds"):
        p.encode([HandleSet("cuboid", np.zeros((1, 12)) + [0, 0, 0, 0.1, 0.1, 0.1, 1, 0, 0, 0, 1, 0])])
    with pytest.raises(ShapeHandlesError, match="not point clouds"):
        v.parse_points(points)
    with pytest.raises(ShapeHandlesError, match="expected codes of shape"):
        v.decode(torch.zeros(2, 5))


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shapehandles.cli.main", *map(str, args)],
                          capture_output=True, text=True, env=ENV, timeout=300)


def test_parse_command_on_mesh_and_point_files(runs, points, tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 0.4, 1.0))
    box.apply_translation((3.0, 1.0, 0.0))
    box.export(tmp_path / "box.obj")
    np.savetxt(tmp_path / "pts.xyz", points)
    ckpt = runs["cuboid-parse"] / "checkpoint.safetensors"
    outs = []
    for src in ("box.obj", "pts.xyz"):
        out = tmp_path / f"{src}.json"
        p = cli("parse", tmp_path / src, "--checkpoint", ckpt, "-o", out)
        assert p.returncode == 0, p.stderr
        outs.append(load_handles(out))
    mesh_hs, pts_hs = outs
    assert np.allclose(mesh_hs.frame.center, (3.0, 1.0, 0.0), atol=0.05)  # back in the mesh's coordinates
    assert json.loads((tmp_path / "box.obj.json").read_text())["meta"]["source"].endswith("box.obj")
    assert len(pts_hs) == 8


def test_parse_command_refuses_too_few_points(runs, tmp_path):
    from shapehandles.cli.commands.parse import main

    src = tmp_path / "few.npy"
    np.save(src, np.random.default_rng(0).random((10, 3)))
    with pytest.raises(ShapeHandlesError, match="too few points"):
        main(src, checkpoint=runs["cuboid-parse"], out=tmp_path / "o.json")
    assert not (tmp_path / "o.json").exists()


def test_parse_command_with_a_damaged_checkpoint_is_one_line(runs, tmp_path):
    src, bad = tmp_path / "pts.npy", tmp_path / "bad.safetensors"
    np.save(src, np.random.default_rng(0).random((100, 3)))
    bad.write_bytes((runs["cuboid-parse"] / "checkpoint.safetensors").read_bytes()[:500])
    p = cli("parse", src, "--checkpoint", bad, "-o", tmp_path / "o.json")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "not a readable checkpoint" in p.stderr, p.stderr
    assert not (tmp_path / "o.json").exists()
