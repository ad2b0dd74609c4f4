"""A fourth handle type registered from outside: a ball (centre + radius, 4 parameters).

The registry is the only place that knows a type (issue #12): once ``ball`` is registered it
trains, evaluates (occupancy, IoU, re-framing), exports, augments, summarises and edits
without any caller knowing its name. A type without the optional parts (transform, editor)
gets one clear error instead.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import trimesh

from shapehandles.edit_layout import SpheresEdit
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet, load_handles, save_handles
from shapehandles.handles import HandleType, get_handle_type, register, unregister

BALLS = np.array([[-0.4, 0.1, 0.0, 0.3], [0.35, -0.2, 0.1, 0.25], [0.0, 0.5, -0.3, 0.15]])


def _ball_distance(points, params):
    c, r = params[..., 0:3], params[..., 3]
    return (points - c[..., None, :]).square().sum(-1).clamp_min(1e-12).sqrt() - r[..., None]


def _ball_inside(points, params):  # numpy or torch
    c, r = params[..., 0:3], params[..., 3]
    return ((points - c[..., None, :]) ** 2).sum(-1) <= (r**2)[..., None]


def _from_raw(raw):
    return torch.cat([0.8 * raw[..., 0:3], 0.05 + 0.2 * (raw[..., 3:4] + 1.0)], dim=-1)


def _to_raw(params):
    return torch.cat([params[..., 0:3] / 0.8, ((params[..., 3:4] - 0.05) / 0.2 - 1.0).clamp(-1, 1)], dim=-1)


def _mesh(params):
    s = trimesh.creation.icosphere(subdivisions=2)
    return params[0:3] + params[3] * np.asarray(s.vertices), np.asarray(s.faces)


def _validate(params):
    bad = np.flatnonzero(params[:, 3] < 0)
    return f"ball {bad[0]} has a negative radius" if len(bad) else None


def _transform(params, R, a, b):
    out = params.copy() if isinstance(params, np.ndarray) else params.clone()
    R = R if isinstance(params, np.ndarray) else torch.as_tensor(R, dtype=params.dtype)
    b = b if isinstance(params, np.ndarray) else torch.as_tensor(b, dtype=params.dtype)
    out[..., 0:3] = a * (params[..., 0:3] @ R.T) + b
    out[..., 3] = a * params[..., 3]
    return out


def _bounds(params):
    c, r = params[:, 0:3], params[:, 3:4]
    return np.stack([c - r, c + r], axis=1)


BALL = HandleType(
    name="ball", num_params=4, param_names=("cx", "cy", "cz", "r"), from_raw=_from_raw, to_raw=_to_raw,
    distance=_ball_distance, signed_distance=_ball_distance, inside=_ball_inside, mesh=_mesh, validate=_validate,
    transform=_transform, bounds=_bounds, editor=SpheresEdit(radii=3, centres=0, count=1),
)
PLAIN = dataclasses.replace(BALL, name="plain_ball", transform=None, bounds=None, editor=None)


@pytest.fixture(scope="module")
def balls():
    register(BALL)
    register(PLAIN)
    yield HandleSet("ball", BALLS.copy())
    unregister("ball")
    unregister("plain_ball")


def _truth(points: np.ndarray) -> np.ndarray:
    return (np.linalg.norm(points[:, None] - BALLS[None, :, :3], axis=-1) <= BALLS[:, 3]).any(1)


def test_registered_and_unregistered(balls):
    assert get_handle_type("ball") is BALL
    unregister("ball")
    with pytest.raises(KeyError, match="unknown handle type 'ball'"):
        get_handle_type("ball")
    register(BALL)


def test_prepare_free_training(balls, tmp_path):
    """A tiny auto-encoder trains on a prepared-format folder of ball sets, through the real loop."""
    from shapehandles.threads import torch_threads
    from shapehandles.train import preset, run

    shapes = tmp_path / "data" / "shapes"
    shapes.mkdir(parents=True)
    for k in range(4):
        params = BALLS[: 1 + k % 3] + [0.05 * k, 0, 0, 0]
        meta = {"id": f"b{k}", "category": "toy", "split": "train"}
        save_handles(HandleSet("ball", params, meta=meta), shapes / f"b{k}.json")
        pts = np.concatenate([BALL.sample_surface(p, 64, seed=k) for p in params])
        np.save(shapes / f"b{k}.points.npy", pts.astype(np.float32))
    cfg = preset("cuboid-ae", handle_type="ball", data=tmp_path / "data", out=tmp_path / "run", num_handles=4,
                 latent_dim=16, hidden=32, num_points=64, batch_size=4, iterations=3, checkpoint_every=3, log_every=1)
    with torch_threads():
        out = run(cfg, progress=False)
    assert (out / "checkpoint.safetensors").is_file()
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    values = [v for r in rows for k, v in r.items() if isinstance(v, float) and k not in ("seconds",)]
    assert len(rows) >= 6 and values and np.all(np.isfinite(values))


def test_occupancy_iou_and_reframing(balls):
    """The pruned union equals the truth; a prediction in another frame is re-framed to IoU 1."""
    from shapehandles.eval.evaluator import evaluate_pair
    from shapehandles.eval.occupancy import handles_occupancy, handles_occupancy_naive
    from shapehandles.eval.protocol import Protocol
    from shapehandles.eval.shapes import Shape

    p = np.random.default_rng(0).uniform(-1, 1, (20_000, 3))
    assert np.array_equal(handles_occupancy(balls, p), _truth(p))
    assert np.array_equal(handles_occupancy_naive(balls, p), _truth(p))
    frame = Frame(np.array([0.2, -0.1, 0.3]), 1.5)  # x_source = 1.5 x + centre
    moved = HandleSet("ball", BALL.transform(BALLS, np.eye(3), 1 / 1.5, -frame.center / 1.5), frame=frame)
    gt = Shape(path=None, handles=HandleSet("ball", BALLS, frame=Frame(np.zeros(3), 1.0)))
    row = evaluate_pair(moved, gt, Protocol(n_volume=20_000, n_surface=2_000, voxel_res=16))
    assert row["iou"] > 0.999 and row["voxel_iou"] > 0.999 and row["chamfer_l1"] < 0.05, row


def test_export_and_summary(balls, tmp_path):
    from shapehandles.summary import summarize
    from shapehandles.viz.export import export_handles

    mesh = trimesh.load(export_handles(balls, tmp_path / "balls.glb"), force="mesh")
    assert len(mesh.faces) == 3 * len(_mesh(BALLS[0])[1])
    np.testing.assert_allclose(mesh.bounds, [(BALLS[:, :3] - BALLS[:, 3:]).min(0), (BALLS[:, :3] + BALLS[:, 3:]).max(0)],
                               atol=1e-6)
    s = summarize(balls, samples=20_000)
    assert s["sum_volume"] == pytest.approx(sum(4 / 3 * np.pi * BALLS[:, 3] ** 3), rel=0.05)


def test_augmentation_rotates_points_and_balls_together(balls, tmp_path):
    from shapehandles.data.handle_dataset import HandleDataset

    (tmp_path / "shapes").mkdir()
    save_handles(HandleSet("ball", BALLS, meta={"id": "b", "split": "train"}), tmp_path / "shapes" / "b.json")
    np.save(tmp_path / "shapes" / "b.points.npy", BALLS[:, :3].astype(np.float32))  # the centres as points
    torch.manual_seed(0)
    item = HandleDataset(tmp_path, augment=True)[0]
    assert not np.allclose(item["params"][:, :3], BALLS[:, :3], atol=1e-3)
    torch.testing.assert_close(item["params"][:, :3], item["points"])  # centres moved with the points
    torch.testing.assert_close(item["params"][:, 3], torch.tensor(BALLS[:, 3], dtype=torch.float32))


def test_editor_state_edits_undo_and_save(balls, tmp_path):
    from shapehandles.editor.state import EditorState

    s = EditorState(balls, tmp_path / "edited.json")
    s.set_centre(1, 0, [0.1, 0.2, 0.3])
    s.set_radius(1, 0, 0.5)
    assert s.handles.params[1].tolist() == [0.1, 0.2, 0.3, 0.5]
    with pytest.raises(ShapeHandlesError, match="this handle has spheres 0 to 0, not 1"):
        s.set_radius(1, 1, 0.2)
    with pytest.raises(ShapeHandlesError, match="needs cuboid or superquadric handles, the set holds ball"):
        s.set_pose(0, [0, 0, 0], [1, 0, 0, 0])
    assert s.undo() and s.handles.params[1].tolist() == [0.1, 0.2, 0.3, 0.25]
    s.replace(HandleSet("ball", BALLS[::-1].copy()))  # colours follow the handles (matched by their boxes)
    assert s.colors.tolist() == [2, 1, 0]
    saved = load_handles(s.save())
    assert saved.type == "ball" and np.array_equal(saved.params, BALLS[::-1]) and saved.meta["edited"]


def test_a_parser_of_a_type_with_a_tensor_only_from_raw_runs_in_numpy(balls):
    """``parse`` runs the network in numpy; a registered type whose ``from_raw`` takes tensors only
    gets its raw outputs as a tensor there, and the handles match the torch model's."""
    from shapehandles.models import ModelConfig, build_model
    from shapehandles.models.numpy_parser import NumpyParser

    config = ModelConfig(kind="parser", handle_type="ball", num_handles=5, latent_dim=32, hidden=16, num_points=64)
    model = build_model(config, seed=1).eval()
    x = np.random.default_rng(1).uniform(-1, 1, size=(2, 64, 3)).astype(np.float32)
    with torch.no_grad():
        _, params, existence = model(torch.from_numpy(x))
    p, e = NumpyParser(config, {k: v.numpy() for k, v in model.state_dict().items()})(x)
    np.testing.assert_allclose(p, params.numpy(), atol=2e-5)
    np.testing.assert_allclose(e, existence.numpy(), atol=2e-5)


def test_a_type_without_the_optional_parts_fails_clearly(balls, tmp_path):
    from shapehandles.data.handle_dataset import HandleDataset
    from shapehandles.editor.state import EditorState
    from shapehandles.eval.occupancy import handles_occupancy
    from shapehandles.eval.shapes import in_frame_of

    plain = HandleSet("plain_ball", BALLS, frame=Frame(np.ones(3), 2.0))
    p = np.random.default_rng(1).uniform(-1, 1, (5_000, 3))
    assert np.array_equal(handles_occupancy(plain, p), _truth(p))  # no bounds: every point tested
    np.testing.assert_allclose(PLAIN.boxes(BALLS), BALL.bounds(BALLS), atol=0.01)  # the meshes' bounds instead
    with pytest.raises(ShapeHandlesError, match="editor edits .*ball.* not 'plain_ball'"):
        EditorState(plain, tmp_path / "x.json")
    with pytest.raises(ShapeHandlesError, match="'plain_ball' handles cannot be re-framed"):
        in_frame_of(plain, Frame(np.zeros(3), 1.0), "pred.json")
    (tmp_path / "shapes").mkdir()
    save_handles(HandleSet("plain_ball", BALLS, meta={"split": "train"}), tmp_path / "shapes" / "b.json")
    with pytest.raises(ShapeHandlesError, match="augmentation does not know how to rotate 'plain_ball'"):
        HandleDataset(tmp_path, augment=True)
