"""Superquadrics fitted to part segmentations, prepared as a dataset, and trained on."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from _train_fixtures import TINY

from shapehandles.data.cuboids import CuboidFitConfig, fit_pca_cuboid
from shapehandles.data.prepare import RecordSettings, prepare
from shapehandles.data.sources import procedural
from shapehandles.data.superquadrics import SuperquadricFitConfig, fit_part_superquadrics, fit_superquadric
from shapehandles.handle_file import load_handles
from shapehandles.handles import get_handle_type
from shapehandles.kernels import superquadric as sq
from shapehandles.train import preset, run

SUPERQUADRIC = get_handle_type("superquadric")
SIZE_TOL = 0.02  # relative, per half-extent
E_TOL = 0.05  # absolute, per exponent


def _rotation(seed: int) -> np.ndarray:
    return trimesh.transformations.random_rotation_matrix(np.random.default_rng(seed).random(3))[:3, :3]


def _rms(points: np.ndarray, params: np.ndarray) -> float:
    d = sq.signed_distance(torch.as_tensor(points, dtype=torch.float64), torch.as_tensor(params, dtype=torch.float64))
    return float(d.square().mean().sqrt())


@pytest.mark.parametrize("e", [(1.0, 1.0), (0.2, 0.2), (0.5, 1.4), (0.1, 1.9)])
def test_fit_recovers_sizes_and_exponents(e):
    """A posed superquadric whose e1 axis (local z) is *not* PCA's last axis: the fit must pick
    it. Axes may come out relabelled where the shape allows (x <-> y always; any axis when
    e1 = e2), so sizes are compared as a set and the surface by its radial error."""
    R = _rotation(7)
    true = np.concatenate([[0.1, -0.2, 0.05], [0.5, 0.2, 0.3], R[:, 0], R[:, 1], e])
    v, f = SUPERQUADRIC.mesh(true)
    pts = SUPERQUADRIC.sample_surface(true, 1000, seed=1)
    fit = fit_superquadric(pts, fit_pca_cuboid(v, f))
    np.testing.assert_allclose(np.sort(fit[3:6]), np.sort(true[3:6]), rtol=SIZE_TOL)
    np.testing.assert_allclose(fit[12:], true[12:], atol=E_TOL)
    np.testing.assert_allclose(fit[:3], true[:3], atol=0.01)
    assert _rms(pts, fit) < 0.005
    if e[0] != e[1]:
        assert abs(fit[5] - true[5]) < SIZE_TOL * true[5]  # local z kept its size: the e1 axis was found


def test_fit_of_a_box_beats_the_inscribed_ellipsoid_and_is_deterministic():
    mesh = trimesh.creation.box(extents=(1.0, 0.6, 0.2))
    pts = trimesh.sample.sample_surface(mesh, 1000, seed=0)[0]
    box = fit_pca_cuboid(mesh.vertices, mesh.faces)
    fit = fit_superquadric(pts, box)
    start = _rms(pts, sq.from_cuboid(torch.as_tensor(box), 1.0).numpy())
    assert _rms(pts, fit) < 0.25 * start, (_rms(pts, fit), start)
    assert fit[12:].max() < 0.5  # box-like
    np.testing.assert_array_equal(fit_superquadric(pts, box), fit)


def test_part_superquadrics_are_valid_and_the_largest_are_kept():
    parts = [trimesh.creation.box(extents=s) for s in ((1, 1, 1), (0.2, 0.2, 0.2), (0.5, 0.5, 0.5))]
    parts.append(trimesh.creation.icosphere(subdivisions=2, radius=0.3))
    mesh = trimesh.util.concatenate(parts)
    labels = np.repeat(np.arange(len(parts)), [len(p.faces) for p in parts])
    hs, n = fit_part_superquadrics(mesh.vertices, mesh.faces, labels)
    assert n == 4 and hs.type == "superquadric" and len(hs) == 4 and SUPERQUADRIC.validate(hs.params) is None
    vol = sq.volume(torch.as_tensor(hs.params)).numpy()
    assert np.all(np.diff(vol) <= 0)
    ball = hs.params[np.argmin(np.abs(vol - 4 / 3 * np.pi * 0.3**3))]
    np.testing.assert_allclose(ball[12:], 1.0, atol=0.1)  # the sphere part is round, the boxes box-like
    assert hs.params[0, 12:].max() < 0.5
    kept, _ = fit_part_superquadrics(mesh.vertices, mesh.faces, labels,
                                      SuperquadricFitConfig(CuboidFitConfig(max_cuboids=2)))
    np.testing.assert_array_equal(kept.params, hs.params[:2])


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    out = tmp_path_factory.mktemp("sq") / "ds"
    items = procedural.list_items(4, seed=0)
    return out, items, prepare(items, RecordSettings("procedural", handles="superquadric", points=128), out,
                               progress=False)


def test_prepare_writes_superquadric_records(prepared):
    out, items, m = prepared
    assert m["counts"]["done"] == 4 and m["handle_type"] == "superquadric"
    assert json.loads((out / "manifest.json").read_text())["handle_type"] == "superquadric"
    for it in items:
        hs = load_handles(out / "shapes" / f"{it.id}.json")
        assert hs.type == "superquadric" and 0 < len(hs) <= 30 and SUPERQUADRIC.validate(hs.params) is None


def test_training_runs_on_prepared_superquadrics(prepared, tmp_path):
    out = prepared[0]
    cfg = preset("cuboid-ae", data=out, out=tmp_path / "run", handle_type="superquadric", split="all",
                 **{**TINY, "iterations": 2, "batch_size": 2})
    run_dir = run(cfg, progress=False)
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert rows and all(np.isfinite(r["loss"]) for r in rows)
