"""The shipped orientation estimator, ``shapehandles orient`` and ``--up auto``.

Procedural shapes (seeds the training never used) are turned by each of the 24 proper axis
rotations; the estimator must find where +Y went. The CLI runs as a real process on real files:
its JSON line, the ``-o`` mesh (turned back onto the Y-up original exactly), ``--up auto`` through
``fit-cuboids`` (the handle file's frame is the estimator's rotation), and bad inputs.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_failure, run_cli

from shapehandles.data.meshes import read_mesh, sample_surface, up_rotation
from shapehandles.data.procedural import generate
from shapehandles.errors import ShapeHandlesError
from shapehandles.orient.estimator import WEIGHTS, estimate_up, load_estimator, normalise_points
from shapehandles.orient.features import profiles
from shapehandles.orient.rotations import axis_index, axis_rotations, up_vectors
from shapehandles.up_axis import UP_AXES

ROOT = Path(__file__).resolve().parents[1]
MIN_ACCURACY = 0.9  # of the 24 rotations x 3 shapes; measured 1.00 (seeds 1-5 of all four categories)


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def z_up_chair(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """A procedural chair written Z-up (``x = Q_z^T p``) with its ``.seg``, and its Y-up vertices."""
    d = tmp_path_factory.mktemp("orient")
    s = generate("chair", 3)
    path = write_obj(d / "chair.obj", s.vertices @ up_rotation("z"), s.faces)
    (d / "chair.seg").write_text("\n".join(map(str, s.labels.tolist())) + "\n")
    return path, s.vertices


def test_weights_are_small_safetensors_without_pickle_and_ship_with_the_package():
    from safetensors import safe_open

    assert WEIGHTS.stat().st_size < 2_000_000
    with safe_open(str(WEIGHTS), framework="pt") as f:  # safetensors: tensors and a JSON header, no code
        config = json.loads(f.metadata()["config"])
        assert config["format"] == "shapehandles-orient/2" and config["members"] == len(config["seeds"]) > 1
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["shapehandles"]
    for name in ("orient/weights.safetensors", "orient/labels.json", "orient/MODEL_CARD.md"):
        assert name in package_data and (ROOT / "src/shapehandles" / name).is_file()
    model, config = load_estimator()
    assert all(sum(w.size + b.size for w, b in m) < 100_000 for m in model.layers) and config["points"] > 0


def _write_weights(path: Path, state: dict, config: dict) -> Path:
    from safetensors.torch import save_file

    save_file({k: v.contiguous() for k, v in state.items()}, str(path), metadata={"config": json.dumps(config)})
    return path


def test_ensemble_averages_its_members_probabilities_and_a_single_network_file_still_reads(tmp_path):
    """The torch ensemble (training) averages its members; the numpy scorer (inference) of its saved
    weights gives the same probabilities, for a five-member file and a one-network (format 1) file."""
    import torch

    from shapehandles.orient.model import UpEnsemble, UpNet

    torch.manual_seed(0)
    x = torch.from_numpy(np.stack([profiles(normalise_points(generate(c, 7).vertices)) for c in ("chair", "animal")]))
    ens = UpEnsemble(3, (16, 8))
    with torch.no_grad():
        mean = torch.stack([torch.softmax(m(x), -1) for m in ens.members]).mean(0)  # the members one by one
        assert torch.allclose(torch.softmax(ens(x), -1), mean, atol=1e-6)
        three = _write_weights(tmp_path / "v2.safetensors", ens.state_dict(),
                               {"format": "shapehandles-orient/2", "widths": [16, 8], "points": 64, "members": 3})
        np.testing.assert_allclose(load_estimator(three)[0](x.numpy()), mean.numpy(), atol=1e-6)
        one = UpNet((16, 8))
        old = _write_weights(tmp_path / "v1.safetensors", one.state_dict(),
                             {"format": "shapehandles-orient/1", "widths": [16, 8], "points": 64})
        model, config = load_estimator(old)
        assert config["members"] == 1
        np.testing.assert_allclose(model(x.numpy()), torch.softmax(one(x), -1).numpy(), atol=1e-6)
    bad = _write_weights(tmp_path / "bad.safetensors", one.state_dict(),  # one network's tensors, three promised
                         {"format": "shapehandles-orient/2", "widths": [16, 8], "points": 64, "members": 3})
    with pytest.raises(ShapeHandlesError, match="do not match"):
        load_estimator(bad)


def test_the_numpy_scorer_matches_the_torch_ensemble_on_the_shipped_weights():
    import torch
    from safetensors.torch import load_file

    from shapehandles.orient.model import UpEnsemble

    scorer, config = load_estimator()
    ens = UpEnsemble(config["members"], tuple(config["widths"]))
    ens.load_state_dict(load_file(str(WEIGHTS)))
    x = torch.from_numpy(np.stack([profiles(normalise_points(generate(c, 9).vertices @ g.T))
                                   for c in ("chair", "table", "airplane", "animal") for g in axis_rotations()[::5]]))
    with torch.no_grad():
        np.testing.assert_allclose(scorer(x.numpy()), torch.softmax(ens(x), -1).numpy(), atol=1e-6)


def test_estimator_recovers_the_24_rotations_of_procedural_shapes():
    right = []
    for category in ("chair", "table", "airplane"):
        s = generate(category, 1)
        points = sample_surface(s.vertices, s.faces, 4096, seed=1)
        for k, g in enumerate(axis_rotations()):
            right.append(np.array_equal(estimate_up(points @ g.T, seed=k).up_vector, g[:, 1]))
    assert np.mean(right) >= MIN_ACCURACY, np.mean(right)


def test_profiles_turn_with_the_shape():
    """An axis rotation of the points permutes the six profiles exactly as it permutes the axes."""
    s = generate("airplane", 2)
    points = normalise_points(sample_surface(s.vertices, s.faces, 2048, seed=2))
    base = profiles(points)
    for g in axis_rotations():
        np.testing.assert_allclose(profiles(points @ g.T)[axis_index(up_vectors() @ g.T)], base, atol=1e-6)


def test_tilt_orbit_is_closed_under_the_axis_rotations_and_the_estimate_turns_with_the_shape():
    """The 24 tilted copies the estimator averages over map onto each other under an axis rotation,
    so its probabilities permute exactly as the axes do, whatever rotation the shape arrived in."""
    from shapehandles.orient.estimator import tilt_orbit

    tilts = tilt_orbit(10.0)
    assert len(tilts) == 24 and np.allclose(tilts @ tilts.transpose(0, 2, 1), np.eye(3))
    s = generate("animal", 2)
    points = sample_surface(s.vertices, s.faces, 4096, seed=2)
    base = estimate_up(points, seed=3).probabilities
    for g in axis_rotations():
        conj = g @ tilts @ g.T
        assert all(np.abs(tilts - c).max(axis=(1, 2)).min() < 1e-12 for c in conj)  # the same set
        turned = estimate_up(points @ g.T, seed=3).probabilities
        np.testing.assert_allclose(turned[axis_index(up_vectors() @ g.T)], base, atol=1e-6)


def test_up_auto_needs_points():
    with pytest.raises(ShapeHandlesError, match="auto needs"):
        up_rotation("auto")


def test_orient_prints_the_up_axis_and_writes_the_mesh_turned_up(z_up_chair, tmp_path):
    path, y_up = z_up_chair
    out = tmp_path / "turned.obj"
    proc = run_cli("orient", path, "-o", out)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.strip().splitlines()
    row = json.loads(line)
    assert row["up_axis"] == "z" and row["up"] == [0.0, 0.0, 1.0]
    assert np.array_equal(row["rotation"], up_rotation("z"))
    assert 1 / 6 < row["confidence"] <= 1 and set(row["probabilities"]) == set(UP_AXES)
    v, f = read_mesh(out)  # the original Y-up chair, about the input's box centre, at its scale
    source, _ = read_mesh(path)
    centre = 0.5 * (source.min(0) + source.max(0))
    np.testing.assert_allclose(v - centre, y_up - 0.5 * (y_up.min(0) + y_up.max(0)), atol=1e-9)
    assert len(f) == len(generate("chair", 3).faces)


def test_up_auto_through_fit_cuboids_uses_the_estimators_rotation(z_up_chair, tmp_path):
    path, _ = z_up_chair
    out = tmp_path / "cuboids.json"
    proc = run_cli("fit-cuboids", path, "--segmentation", path.with_suffix(".seg"), "--up", "auto", "-o", out)
    assert proc.returncode == 0, proc.stderr
    frame = json.loads(out.read_text())["frame"]
    row = json.loads(run_cli("orient", path).stdout)
    np.testing.assert_array_equal(np.array(frame["rotation"]), np.array(row["rotation"]).T)


def test_orient_bad_inputs_fail_cleanly(z_up_chair, tmp_path):
    path, _ = z_up_chair
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    (tmp_path / "empty.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    cases = [
        (("orient", tmp_path / "missing.obj"), "not found"),
        (("orient", tmp_path / "junk.obj"), "junk.obj"),
        (("orient", tmp_path / "empty.obj"), "empty.obj"),
        (("orient", path, "-o", tmp_path / "turned.txt"), ".obj"),
        (("orient", path, "-o", path), "input"),
    ]
    for args, needle in cases:
        proc = run_cli(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert_clean_failure(proc, needle)
    assert not (tmp_path / "turned.txt").exists()
