"""IoU, Chamfer and F-score on shapes with known answers, on the protocol's seeded points."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from shapehandles.eval.evaluator import evaluate_pair
from shapehandles.eval.metrics import iou, surface_scores
from shapehandles.eval.protocol import volume_points, voxel_centres
from shapehandles.eval.shapes import Shape
from shapehandles.eval.occupancy import handles_occupancy
from shapehandles.eval.surface import sample_handles_surface
from shapehandles.handle_file import Frame, HandleSet


def _box(cx: float, half: float = 0.4) -> list[float]:
    return [cx, 0.0, 0.0, half, half, half, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]


def _shape(*boxes) -> Shape:
    return Shape(path=Path("gt.json"), handles=HandleSet("cuboid", list(boxes)))


def test_protocol_points_are_seeded_and_in_range():
    p = volume_points()
    assert p.shape == (100_000, 3) and np.abs(p).max() <= 1.05
    assert np.array_equal(p, np.random.default_rng(0).uniform(-1.05, 1.05, (100_000, 3)))
    g = voxel_centres()
    assert g.shape == (32**3, 3) and np.isclose(g.min(), -1 + 1 / 32) and np.isclose(g.max(), 1 - 1 / 32)


def test_box_iou_with_itself_disjoint_and_half_overlap():
    p = volume_points()
    a = handles_occupancy(HandleSet("cuboid", [_box(0.0)]), p)
    assert iou(a, a) == 1.0
    far = handles_occupancy(HandleSet("cuboid", [_box(0.9, 0.05)]), p)
    assert iou(a, far) == 0.0
    half = handles_occupancy(HandleSet("cuboid", [_box(0.4)]), p)  # overlaps half of a's volume
    # |A∩B| = V/2, |A∪B| = 3V/2 -> 1/3; with ~7k points per box the sampling error is ~0.006.
    assert abs(iou(a, half) - 1 / 3) < 0.02


def test_iou_of_two_empty_sets_is_undefined():
    z = np.zeros(10, bool)
    assert math.isnan(iou(z, z))


def test_chamfer_of_identical_points_is_zero_and_grows_with_offset():
    pts = np.random.default_rng(0).normal(size=(5000, 3))
    s = surface_scores(pts, pts, 0.02)
    assert s["chamfer_l1"] == 0.0 and s["chamfer_l2"] == 0.0 and s["fscore"] == 1.0
    shifted = surface_scores(pts + [0.1, 0, 0], pts, 0.02)
    assert 0.0 < shifted["chamfer_l1"] <= 0.1 + 1e-12 and shifted["chamfer_l2"] <= 0.01 + 1e-12


def test_chamfer_of_two_points_is_their_distance():
    s = surface_scores(np.array([[0.0, 0, 0]]), np.array([[0.3, 0.4, 0]]), 0.02)
    assert s["chamfer_l1"] == pytest.approx(0.5) and s["chamfer_l2"] == pytest.approx(0.25) and s["fscore"] == 0.0


def test_union_surface_drops_buried_faces():
    two = HandleSet("cuboid", [_box(0.0), _box(0.4)])  # overlapping: inner faces are buried
    s = sample_handles_surface(two, 20_000, seed=3)
    assert s.shape == (20_000, 3)
    # The union is the box [-0.4, 0.8] x [-0.4, 0.4]^2: every sample on its boundary.
    lo, hi = np.array([-0.4, -0.4, -0.4]), np.array([0.8, 0.4, 0.4])
    on_boundary = (np.isclose(s, lo, atol=1e-9) | np.isclose(s, hi, atol=1e-9)).any(1)
    assert on_boundary.all()
    assert ((s >= lo - 1e-9) & (s <= hi + 1e-9)).all()


def test_evaluate_pair_identical_sets_are_perfect():
    gt = _shape(_box(0.0), _box(0.5, 0.2))
    row = evaluate_pair(HandleSet("cuboid", [_box(0.0), _box(0.5, 0.2)]), gt)
    assert row["iou"] == 1.0 and row["voxel_iou"] == 1.0 and row["handles"] == 2 and row["gt_handles"] == 2
    # Independent samples of the same surface: small but not zero Chamfer, F-score near 1.
    assert row["chamfer_l1"] < 0.01 and row["fscore"] > 0.99


def test_evaluate_pair_reframes_prediction_into_gt_frame():
    gt_set = HandleSet("cuboid", [_box(0.0)], frame=Frame(np.array([1.0, 2.0, 3.0]), 2.0))
    # The same box in another canonical frame: x_src = 4 x + (1, 2, 3) -> half-extent 0.2.
    pred = HandleSet("cuboid", [_box(0.0, 0.2)], frame=Frame(np.array([1.0, 2.0, 3.0]), 4.0))
    row = evaluate_pair(pred, Shape(path=Path("gt.json"), handles=gt_set), surface=False)
    assert row["iou"] == 1.0


def test_empty_prediction_scores_zero():
    row = evaluate_pair(HandleSet("cuboid", [_box(0.0)], existence=[0.2]), _shape(_box(0.0)))
    assert row["iou"] == 0.0 and row["handles"] == 0 and math.isnan(row["chamfer_l1"]) and row["fscore"] == 0.0


def _random_sphere_triangles(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([rng.uniform(0.05, 0.2, (4, 3)), rng.uniform(-0.5, 0.5, (4, 9))], 1)


def _random_superquadrics(rng: np.random.Generator) -> np.ndarray:
    c, l = rng.uniform(-0.5, 0.5, (4, 3)), rng.uniform(0.1, 0.4, (4, 3))
    return np.concatenate([c, l, rng.normal(size=(4, 6)), rng.uniform(0.1, 2, (4, 2))], 1)


@pytest.mark.parametrize("kind,random_params", [("sphere_triangle", _random_sphere_triangles),
                                                ("superquadric", _random_superquadrics)])
def test_reframing_preserves_the_source_shape(kind, random_params):
    from shapehandles.eval.shapes import in_frame_of

    params = random_params(np.random.default_rng(0))
    src_frame, gt_frame = Frame(np.array([0.3, -1.0, 2.0]), 1.5), Frame(np.array([0.1, -0.8, 2.2]), 2.0)
    pred = HandleSet(kind, params, frame=src_frame)
    moved = in_frame_of(pred, gt_frame, "pred")
    # A point inside in the source coordinates is inside after re-framing, and vice versa.
    p_src = src_frame.to_source(np.random.default_rng(1).uniform(-1, 1, (5000, 3)))
    a = handles_occupancy(pred, src_frame.to_canonical(p_src))
    b = handles_occupancy(moved, gt_frame.to_canonical(p_src))
    assert a.sum() > 50 and np.mean(a != b) < 1e-3  # equal up to points on the boundary


def test_summary_means_per_category_and_empty_predictions():
    from shapehandles.eval.report import build_report, markdown

    rows = [
        {"id": "a", "category": "x", "iou": 0.5, "chamfer_l1": 0.1, "handles": 2},
        {"id": "b", "category": "x", "iou": 0.0, "chamfer_l1": math.nan, "handles": 0},
        {"id": "c", "category": None, "iou": 1.0, "chamfer_l1": 0.3, "handles": 1},
    ]
    rep = build_report(rows, "p", "g", [])
    cats = rep["categories"]
    assert cats["x"]["iou"] == 0.25 and cats["x"]["chamfer_l1"] == 0.1 and cats["x"]["empty"] == 1
    assert cats["-"]["n"] == 1 and cats["all"]["n"] == 3 and cats["all"]["iou"] == 0.5
    assert rep["rows"][1]["chamfer_l1"] is None  # strict JSON: no NaN
    assert "1 prediction(s) had no existing handle" in markdown(rep)
