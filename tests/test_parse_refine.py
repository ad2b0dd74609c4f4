"""``parse --refine``: the parsed handles fitted to the input's own points, never worse than the parse."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _train_fixtures import TINY, make_dataset
from conftest import assert_clean_failure, run_cli

from shapehandles.apps.refine import Objective, RefineSettings, refine_handles
from shapehandles.data.meshes import normalise
from shapehandles.data.procedural import generate
from shapehandles.handles import get_handle_type

SPHERES = [[[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0]], [[0.2, 0.1, 0.1, 0, 0, 0, 0.6, 0.1, 0, 0.3, 0.4, 0]]]


@pytest.fixture(scope="module")
def parsers(tmp_path_factory) -> dict[str, Path]:
    """Barely trained parsers (3 iterations), so their parses are rough and leave room to refine."""
    from shapehandles.threads import torch_threads
    from shapehandles.train import preset, run

    d = tmp_path_factory.mktemp("refine")
    tiny = {**TINY, "iterations": 3, "checkpoint_every": 3}
    with torch_threads():
        return {
            "cuboid": run(preset("cuboid-parse", data=make_dataset(d / "c"), out=d / "pc", **tiny), progress=False),
            "sphere_triangle": run(preset("spheremesh-parse", out=d / "ps", **tiny,
                                          data=make_dataset(d / "s", shapes=SPHERES, handle_type="sphere_triangle")),
                                   progress=False),
        }


def canonical_points(category: str, seed: int) -> np.ndarray:
    from shapehandles.data.meshes import sample_surface

    s = generate(category, seed)
    return normalise(sample_surface(s.vertices, s.faces, 4000, seed))[0]


@pytest.mark.parametrize("revive", [True, False])
@pytest.mark.parametrize("kind", ["cuboid", "sphere_triangle"])
def test_refine_never_ends_worse_and_reports_its_objective_honestly(parsers, kind, revive):
    from shapehandles.inference import load_checkpoint

    model = load_checkpoint(parsers[kind])
    for category, seed in (("chair", 1), ("airplane", 2), ("animal", 3)):
        pts = canonical_points(category, seed)
        hs = model.parse_points(pts, normalize=False)
        out, s = refine_handles(hs, pts, RefineSettings(steps=30, revive=revive))
        assert s["objective_after"] <= s["objective_before"], (category, s)
        objective = Objective(get_handle_type(kind), _subset(pts), 64, 0)
        assert objective(out.params[out.existence > 0.5]) == pytest.approx(s["objective_after"], rel=1e-6)
        assert objective(hs.params[hs.existence > 0.5]) == pytest.approx(s["objective_before"], rel=1e-6)
        kept = np.flatnonzero(hs.existence > 0.5)
        assert set(s["pruned"]) <= set(kept.tolist())  # only parsed handles go, and each is named
        assert not set(s["revived"]) & set(kept.tolist()) and (revive or s["revived"] == [])
        assert (out.existence > 0.5).sum() == len(kept) - len(s["pruned"]) + len(s["revived"]) >= 1
        lo, hi = get_handle_type(kind).boxes(out.params[out.existence > 0.5]).transpose(1, 0, 2)
        assert lo.min() > -2 and hi.max() < 2  # no handle explodes


def _subset(pts: np.ndarray) -> np.ndarray:
    """The points refine_handles keeps (its default 2048, seed 0)."""
    n = RefineSettings().points
    return pts[np.random.default_rng(0).choice(len(pts), n, replace=False)] if len(pts) > n else pts


@pytest.mark.parametrize("revive", [True, False])
def test_a_switched_off_handle_comes_back_where_the_others_miss_points(revive):
    """Points on two boxes, the parse keeps only the first: reviving the second (switched off, in
    place) covers the rest; without ``revive`` it stays off."""
    from shapehandles.handle_file import HandleSet

    ht = get_handle_type("cuboid")
    rot = [1.0, 0, 0, 0, 1, 0]
    params = np.array([[-0.4, 0, 0, 0.2, 0.3, 0.2, *rot], [0.4, 0, 0, 0.2, 0.2, 0.3, *rot]])
    pts = np.concatenate([ht.sample_surface(p, 1500, seed=k) for k, p in enumerate(params)])
    hs = HandleSet("cuboid", params, np.array([0.9, 0.1]))
    out, s = refine_handles(hs, pts, RefineSettings(steps=5, revive=revive))
    if revive:
        assert s["revived"] == [1] and s["pruned"] == [] and out.existence[1] == 1.0
        assert s["objective_after"] < 0.2 * s["objective_before"]
    else:
        assert s["revived"] == [] and out.existence[1] == 0.1


def test_a_refinement_that_would_be_worse_keeps_the_parse(parsers):
    from shapehandles.inference import load_checkpoint

    pts = canonical_points("chair", 4)
    hs = load_checkpoint(parsers["cuboid"]).parse_points(pts, normalize=False)
    out, s = refine_handles(hs, pts, RefineSettings(steps=15, lr=3.0))  # steps far too large: it diverges
    assert s["objective_after"] == s["objective_before"] and s["pruned"] == s["revived"] == []
    assert np.array_equal(out.params, hs.params) and np.array_equal(out.existence, hs.existence)


_PROBE = """
import sys
from shapehandles.cli.main import main
main(sys.argv[1:])
print("dynamo:", "torch._dynamo" in sys.modules)
"""


def test_the_refinements_adam_is_torch_optims_to_the_bit():
    import torch

    from shapehandles.fitting.refine import _adam_update

    a = torch.randn(7, 12, generator=torch.Generator().manual_seed(0)).requires_grad_(True)
    b = a.detach().clone().requires_grad_(True)
    opt, m, v = torch.optim.Adam([a], lr=0.01), torch.zeros_like(b), torch.zeros_like(b)
    for t in range(50):
        opt.zero_grad()
        (a.sin() ** 2 + a**4).sum().backward()
        opt.step()
        b.grad = None
        (b.sin() ** 2 + b**4).sum().backward()
        with torch.no_grad():
            _adam_update(b, b.grad, m, v, t + 1, 0.01)
    assert torch.equal(a, b)


def test_parse_refine_on_a_mesh_writes_the_summary_and_bad_steps_are_refused(parsers, tmp_path):
    import trimesh

    s = generate("table", 5)
    mesh = tmp_path / "table.obj"
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(mesh)
    out = tmp_path / "refined.json"
    argv = ["parse", str(mesh), "--checkpoint", str(parsers["cuboid"]), "--refine", "--revive", "--steps", "20", "-o", str(out)]
    proc = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    meta = json.loads(out.read_text())["meta"]["refine"]
    assert meta["steps"] == 20 and meta["objective_after"] <= meta["objective_before"]
    assert "refined: objective" in proc.stdout
    assert proc.stdout.strip().splitlines()[-1] == "dynamo: False"  # torch.optim's 1 s import is not paid
    assert f"{len(meta['pruned'])} pruned, {len(meta['revived'])} revived" in proc.stdout
    for flags, needle in ((["--refine", "--steps", "0"], "--steps must be at least 1"), (["--steps", "20"], "--steps needs --refine"),
                          (["--revive"], "--revive needs --refine")):
        bad = run_cli("parse", mesh, "--checkpoint", parsers["cuboid"], *flags, "-o", tmp_path / "x.json")
        assert_clean_failure(bad, needle)
        assert bad.returncode == 2 and not (tmp_path / "x.json").exists()


def test_parse_surface_takes_an_up_name_or_its_rotation_and_maps_back(parsers):
    """``parse_surface`` with ``up="z"`` and with the z rotation give the same handles, whose frame
    maps them into the input's (Z-up) coordinates; the refined set carries its summary."""
    from shapehandles.apps.parse import parse_surface
    from shapehandles.data.meshes import up_rotation
    from shapehandles.inference import load_checkpoint

    model = load_checkpoint(parsers["cuboid"], device="cpu")
    y_up = canonical_points("chair", 3) * 2.0 + np.array([1.0, -3.0, 0.5])
    q = up_rotation("z")
    z_up = y_up @ q  # the same chair, standing along +Z
    by_name = parse_surface(model, z_up, "z", seed=0, refine=RefineSettings(steps=5, seed=0))
    by_matrix = parse_surface(model, z_up, q, seed=0)
    np.testing.assert_array_equal(by_name.handles.params, by_matrix.handles.params)
    np.testing.assert_allclose(by_name.handles.frame.rotation, q.T)
    upright = parse_surface(model, y_up, "y", seed=0).handles
    np.testing.assert_allclose(by_name.handles.params, upright.params, atol=1e-5)  # the model saw one chair
    np.testing.assert_allclose(by_name.handles.frame.to_source(np.zeros((1, 3))),
                               upright.frame.to_source(np.zeros((1, 3))) @ q, atol=1e-9)
    assert "refine" in by_name.refined.meta and set(by_name.seconds) == {"parse", "refine"}


def test_view_maps_are_distinct_orthogonal_maps_keeping_up_each_then_mirrored_and_bad_counts_are_refused():
    from shapehandles.apps.parse import MAX_VIEWS, view_maps
    from shapehandles.errors import ShapeHandlesError

    for count in (1, 2, 3, 8, MAX_VIEWS):
        maps = view_maps(count)
        assert len(maps) == count and len({m.round(9).tobytes() for m in maps}) == count
        np.testing.assert_array_equal(maps[0], np.eye(3))
        for m in maps:
            np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
            np.testing.assert_allclose(m @ [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # +Y stays up
        assert [round(np.linalg.det(m)) for m in maps] == [1, -1] * (count // 2) + [1] * (count % 2)
    quarter = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(view_maps(8)[2], quarter, atol=1e-12)  # 8: the quarter turns
    np.testing.assert_allclose(view_maps(8)[3], quarter @ np.diag([-1.0, 1.0, 1.0]), atol=1e-12)
    for bad in (0, MAX_VIEWS + 1):
        with pytest.raises(ShapeHandlesError, match="views must be 1 to 32"):
            view_maps(bad)


def test_best_view_keeps_the_view_whose_mapped_back_handles_score_lowest(parsers):
    """Against a loop that parses each view and maps its sphere-triangles back by hand (centres
    ``x -> m^T x``, radii kept): the same scores, the lowest one's handles, and one view is the parse."""
    from shapehandles.apps.parse import best_view, view_maps
    from shapehandles.inference import load_checkpoint

    model = load_checkpoint(parsers["sphere_triangle"], device="cpu")
    pts = canonical_points("chair", 5)
    objective = Objective(get_handle_type("sphere_triangle"), _subset(pts), 64, 0)
    best = best_view(model, pts, 8, 0, RefineSettings())
    backs, scores = [], []
    for m in view_maps(8):
        hs = model.parse_points(pts @ m.T, normalize=False)
        back = hs.params.copy()
        back[:, 3:] = (hs.params[:, 3:].reshape(-1, 3, 3) @ m).reshape(-1, 9)  # rows: x m = (m^T x)^T
        backs.append(back)
        scores.append(objective(back[hs.existence > 0.5]))
    assert best.meta["views"]["objectives"] == pytest.approx(scores, rel=1e-6)
    assert best.meta["views"]["chosen"] == int(np.argmin(scores)) and best.meta["views"]["tried"] == 8
    np.testing.assert_allclose(best.params, backs[int(np.argmin(scores))], atol=1e-6)
    one = best_view(model, pts, 1, 0, RefineSettings())
    np.testing.assert_array_equal(one.params, model.parse_points(pts, normalize=False).params)


def test_best_view_of_parses_without_handles_is_the_first_view(parsers):
    """Every view scores infinite when no handle exists: the input's own view (0) is kept."""
    from shapehandles.apps.parse import best_view
    from shapehandles.inference import load_checkpoint

    model = load_checkpoint(parsers["sphere_triangle"], device="cpu")

    class NoneExist:  # the real parser, its existences zeroed: a parse with no handle
        handle_type = model.handle_type

        def parse_points(self, points, **kw):
            hs = model.parse_points(points, **kw)
            hs.existence[:] = 0.0
            return hs

    pts = canonical_points("chair", 5)
    best = best_view(NoneExist(), pts, 4, 0, RefineSettings())
    assert best.meta["views"] == {"tried": 4, "chosen": 0, "objectives": [None] * 4}
    np.testing.assert_array_equal(best.params, model.parse_points(pts, normalize=False).params)


def test_parse_views_writes_the_chosen_view_and_a_bad_count_is_refused(parsers, tmp_path):
    import trimesh

    s = generate("chair", 6)
    mesh = tmp_path / "chair.obj"
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(mesh)
    out = tmp_path / "views.json"
    proc = run_cli("parse", mesh, "--checkpoint", parsers["sphere_triangle"], "--views", "4", "--refine", "--steps", "5",
                   "-o", out)
    assert proc.returncode == 0, proc.stderr
    meta = json.loads(out.read_text())["meta"]
    assert meta["views"]["tried"] == 4 and len(meta["views"]["objectives"]) == 4 and "refine" in meta
    assert meta["refine"]["objective_before"] == pytest.approx(min(meta["views"]["objectives"]), rel=1e-9)
    assert f"best of 4 views: view {meta['views']['chosen']}" in proc.stdout
    for bad in ("0", "33"):
        proc = run_cli("parse", mesh, "--checkpoint", parsers["sphere_triangle"], "--views", bad, "-o", tmp_path / "x.json")
        assert_clean_failure(proc, "--views must be 1 to 32")
        assert proc.returncode == 2 and not (tmp_path / "x.json").exists()
