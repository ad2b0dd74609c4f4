"""The shipped front estimator, ``orient``'s front and ``parse --front auto``.

Procedural shapes (seeds the training never used; they face +Z) are turned about +Y by each
quarter turn; the estimator must find where +Z went, its side views and probabilities must turn
exactly with the shape, its numpy scorer must match the torch ensemble, and the CLI must compose
the front turn into the handle file's frame.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_clean_failure, run_cli

from shapehandles.data.meshes import sample_surface, up_rotation
from shapehandles.data.procedural import generate
from shapehandles.orient.estimator import normalise_points
from shapehandles.orient.front import FRONT_NAMES, FRONTS, WEIGHTS, estimate_front, front_profiles, load_front, yaw
from test_orient import write_obj

MIN_ACCURACY = 0.9  # of 4 turns x 3 categories x 3 seeds; measured 1.00 (bm_front.py, seeds 1-20)


def _points(category: str, seed: int) -> np.ndarray:
    s = generate(category, seed)
    return sample_surface(s.vertices, s.faces, 4096, seed=seed)


def test_yaw_takes_plus_z_to_each_front_in_turn():
    for k, f in enumerate(FRONTS):
        np.testing.assert_allclose(yaw(k) @ np.array([0.0, 0.0, 1.0]), f, atol=1e-12)
        assert np.isclose(np.linalg.det(yaw(k)), 1.0)


def test_side_views_and_probabilities_turn_with_the_shape():
    """A quarter turn of the upright input permutes the four views, and so the four probabilities."""
    p = normalise_points(_points("chair", 4)[:2048])
    views, probs = front_profiles(p), estimate_front(p).probabilities
    for j in range(4):
        turned = p @ yaw(j).T
        np.testing.assert_allclose(front_profiles(turned), np.roll(views, j, axis=0), atol=1e-6)
        np.testing.assert_allclose(estimate_front(turned).probabilities, np.roll(probs, j), atol=1e-5)


def test_estimator_recovers_the_front_of_procedural_shapes():
    right = [estimate_front(_points(c, seed) @ yaw(k).T, seed=k).front == FRONT_NAMES[k]
             for c in ("chair", "airplane", "animal") for seed in (1, 2, 3) for k in range(4)]
    assert np.mean(right) >= MIN_ACCURACY, np.mean(right)


def test_the_numpy_scorer_matches_the_torch_ensemble_on_the_shipped_weights():
    import torch
    from safetensors.torch import load_file

    from shapehandles.orient.front import SIZE
    from shapehandles.orient.model import UpEnsemble

    scorer, config = load_front()
    assert WEIGHTS.stat().st_size < 1_000_000 and config["members"] == len(config["seeds"]) > 1
    ens = UpEnsemble(config["members"], tuple(config["widths"]), SIZE)
    ens.load_state_dict(load_file(str(WEIGHTS)))
    x = np.stack([front_profiles(normalise_points(_points(c, 9)[:2048] @ yaw(k).T)) for c in ("chair", "animal") for k in range(4)])
    with torch.no_grad():
        np.testing.assert_allclose(scorer(x), torch.softmax(ens(torch.from_numpy(x)), -1).numpy(), atol=1e-6)


@pytest.fixture(scope="module")
def turned_chair(tmp_path_factory):
    """A procedural chair written Z-up and facing the input's -X (its +Z front turned by yaw(3))."""
    s = generate("chair", 3)
    q = yaw(3).T @ up_rotation("z")  # the input's coordinates -> upright, front +Z
    return write_obj(tmp_path_factory.mktemp("front") / "chair.obj", s.vertices @ q, s.faces), q


def test_orient_prints_the_front_and_turns_it_to_plus_z_with_front(turned_chair, tmp_path):
    path, q = turned_chair
    row = json.loads(run_cli("orient", path).stdout)
    np.testing.assert_allclose(row["front"], [-1.0, 0.0, 0.0], atol=1e-12)  # q^T (+Z)
    assert np.array_equal(row["rotation"], up_rotation("z")) and 0.25 < row["front_confidence"] <= 1
    row = json.loads(run_cli("orient", path, "--front").stdout)
    np.testing.assert_allclose(row["rotation"], q, atol=1e-12)


def test_parse_front_auto_turns_the_front_to_the_models(turned_chair, tmp_path):
    """The shipped chair models were trained on COSEG chairs, which face +X: the handle file's
    frame must take the chair's front there (canonical = frame.R^T x_source)."""
    path, _ = turned_chair
    for front, expected in (("keep", up_rotation("z")), ("auto", yaw(1) @ yaw(3).T @ up_rotation("z"))):
        out = tmp_path / f"{front}.json"
        proc = run_cli("parse", path, "--category", "chair", "--handles", "cuboid", "--up", "z", "--front", front, "-o", out)
        assert proc.returncode == 0, proc.stderr
        rotation = np.array(json.loads(out.read_text())["frame"]["rotation"])
        np.testing.assert_allclose(rotation.T, expected, atol=1e-12)


def test_front_bad_inputs_fail_cleanly(turned_chair, tmp_path):
    from shapehandles.errors import ShapeHandlesError
    from shapehandles.pretrained import read_card, shipped

    path, _ = turned_chair
    proc = run_cli("parse", path, "--category", "chair", "--front", "sideways", "-o", tmp_path / "x.json")
    assert proc.returncode == 2 and not (tmp_path / "x.json").exists()
    card = next(m for m in shipped() if m.name == "chair-cuboid").folder / "MODEL_CARD.md"
    bad = tmp_path / "MODEL_CARD.md"
    bad.write_text(card.read_text().replace("front: x", "front: up"))
    with pytest.raises(ShapeHandlesError, match="front 'up'"):
        read_card(bad)
    (tmp_path / "junk.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ShapeHandlesError, match="cannot read front weights"):
        load_front(tmp_path / "junk.safetensors")
    assert_clean_failure(run_cli("orient", tmp_path / "missing.obj", "--front"), "not found")
    with pytest.raises(ShapeHandlesError, match="cannot estimate the front of points with NaN"):
        estimate_front(np.full((500, 3), np.nan))


def test_prepare_front_auto_turns_each_record_to_face_plus_z(tmp_path):
    """``prepare folder --front auto``: a chair written facing -X gets a record whose frame takes
    its front to +Z (canonical = frame.R^T x_source); ``--front keep`` leaves it as written."""
    s = generate("chair", 3)
    root = tmp_path / "meshes"
    root.mkdir()
    write_obj(root / "chair.obj", s.vertices @ yaw(3).T, s.faces)  # x_source = yaw(3) p: front at -X
    (root / "chair.seg").write_text("\n".join(map(str, s.labels.tolist())) + "\n")
    for front, expected in (("keep", np.eye(3)), ("auto", yaw(3).T)):
        out = tmp_path / front
        proc = run_cli("prepare", "folder", "--root", root, "--category", "chair", "--front", front, "-o", out, "--quiet")
        assert proc.returncode == 0, proc.stderr
        (record,) = (out / "shapes").glob("*.json")
        rotation = np.array(json.loads(record.read_text())["frame"].get("rotation", np.eye(3).tolist()))
        np.testing.assert_allclose(rotation.T, expected, atol=1e-12)
    proc = run_cli("prepare", "folder", "--root", root, "--category", "chair", "-o", tmp_path / "auto", "--quiet")
    assert proc.returncode == 2 and "front" in proc.stderr  # a resumed folder keeps its settings
