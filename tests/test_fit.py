"""The training-free fit (``shapehandles fit``, issue #16): it recovers known primitive arrangements
from their own meshes, writes a normal handle file in the source frame, and refuses bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_clean_failure, run_cli
from shapehandles.data.meshes import load_mesh, read_mesh
from shapehandles.eval.evaluator import evaluate_pair
from shapehandles.eval.shapes import Shape
from shapehandles.fitting.init import split_regions
from shapehandles.fitting.targets import make_targets
from shapehandles.handle_file import HandleSet, load_handles
from shapehandles.handles import get_handle_type

FAST = ("--resolution", "24", "--steps", "150", "--quiet")  # seconds, not the default's quality


def _box(c, half, e=None):
    row = [*c, *half, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    return row if e is None else row + list(e)


# Three primitives (in source coordinates: scale 3, shifted) that touch or overlap a little.
ARRANGEMENTS = {
    "superquadric": np.array([
        _box((0.0, 0.0, 0.0), (0.6, 0.15, 0.4), (0.3, 0.3)),  # a slab
        _box((0.0, 0.45, 0.0), (0.25, 0.3, 0.25), (1.0, 1.0)),  # an ellipsoid on it
        _box((0.55, -0.45, 0.3), (0.1, 0.1, 0.35), (0.3, 1.0)),  # a cylinder-like leg (axis z)
    ]),
    "cuboid": np.array([
        _box((0.0, 0.0, 0.0), (0.6, 0.1, 0.4)),
        _box((0.0, 0.4, -0.3), (0.6, 0.3, 0.1)),
        _box((-0.5, -0.4, 0.3), (0.1, 0.3, 0.1)),
    ]),
}
SHIFT, SCALE = np.array([10.0, -2.0, 5.0]), 3.0


def _source(params: np.ndarray, kind: str) -> np.ndarray:
    """The arrangement in source coordinates (``x -> SCALE x + SHIFT``)."""
    return get_handle_type(kind).transform(params, np.eye(3), SCALE, SHIFT)


def _write_soup(path: Path, params: np.ndarray, kind: str) -> Path:
    """The primitives' meshes, concatenated (a soup: they interpenetrate), as an OFF file."""
    ht = get_handle_type(kind)
    vs, fs, n = [], [], 0
    for p in params:
        v, f = ht.mesh(p)
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    v, f = np.concatenate(vs), np.concatenate(fs)
    lines = ["OFF", f"{len(v)} {len(f)} 0", *(" ".join(f"{x:.9g}" for x in r) for r in v), *(f"3 {a} {b} {c}" for a, b, c in f)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("kind", ["superquadric", "cuboid"])
def test_fit_recovers_three_primitives(tmp_path, kind):
    truth = _source(ARRANGEMENTS[kind], kind)
    mesh = _write_soup(tmp_path / "three.off", truth, kind)
    out = tmp_path / "fit.json"
    proc = run_cli("fit", mesh, "--handles", kind, "-o", out, *FAST)
    assert proc.returncode == 0, proc.stderr
    pred = load_handles(out)
    assert pred.type == kind and 1 <= len(pred.params) <= 16
    frame = load_mesh(mesh).frame  # the ground truth in the mesh's canonical frame, as the evaluator wants
    canonical = get_handle_type(kind).transform(truth, np.eye(3), 1.0 / frame.scale, -frame.center / frame.scale)
    row = evaluate_pair(pred, Shape(mesh, handles=HandleSet(kind, canonical, frame=frame)), surface=False)
    assert row["iou"] >= 0.95, row


def test_written_file_loads_and_exports_over_the_input(tmp_path):
    kind = "cuboid"
    mesh = _write_soup(tmp_path / "three.off", _source(ARRANGEMENTS[kind], kind), kind)
    out = tmp_path / "fit.json"
    assert run_cli("fit", mesh, "--handles", kind, "--max-handles", "4", "-o", out, *FAST).returncode == 0
    info = run_cli("info", out, "--json-output")
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["type"] == kind
    assert len(load_handles(out).params) <= 4
    glb = tmp_path / "fit.obj"
    assert run_cli("export", out, "-o", glb).returncode == 0
    exported, _ = read_mesh(glb)
    source, _ = read_mesh(mesh)
    # export writes the source's coordinates: the boxes' mesh lies over the input (1 % of its size)
    size = np.ptp(source, axis=0).max()
    assert np.abs(exported.min(0) - source.min(0)).max() < 0.01 * size
    assert np.abs(exported.max(0) - source.max(0)).max() < 0.01 * size


def test_split_and_fit_finds_a_table_s_legs(tmp_path):
    """A thick top holding most cells on four thin corner legs: every cut at a quantile of the cells
    lies in the top, and the four legs' common box is nearly empty; counting a cut's sides by their
    connected components and cutting at fractions of the extent too gives the top and each leg."""
    legs = [_box((x, -0.3, z), (0.03, 0.3, 0.03)) for x in (-0.55, 0.55) for z in (-0.55, 0.55)]
    truth = np.array([_box((0.0, 0.06, 0.0), (0.6, 0.06, 0.6)), *legs])
    v, f = read_mesh(_write_soup(tmp_path / "table.off", truth, "cuboid"))
    targets = make_targets(v / np.linalg.norm(v, axis=1).max(), f, resolution=32, n_points=2000)
    regions = split_regions(targets, 16)
    assert len(regions) >= 5
    top = targets.cell_centres(regions[0])
    assert np.ptp(top[:, 1]) < 0.2 and len(regions[0]) > 0.7 * targets.voxels.sum()  # the top alone
    assert sorted(len(r) for r in regions[1:5]) == pytest.approx([len(regions[1])] * 4, rel=0.3)  # four legs


def test_bad_inputs_are_refused_cleanly(tmp_path):
    kind = "cuboid"
    mesh = _write_soup(tmp_path / "three.off", ARRANGEMENTS[kind], kind)
    out = tmp_path / "fit.json"
    empty = tmp_path / "empty.off"
    empty.write_text("OFF\n0 0 0\n")
    text = tmp_path / "notes.obj"
    text.write_text("this is not a mesh\n")
    cases = [
        ((mesh, "--max-handles", "0"), ("--max-handles", "at least 1")),
        ((empty,), ("empty.off",)),
        ((tmp_path / "missing.off",), ("missing.off",)),
        ((text,), ("notes.obj",)),
    ]
    for args, needles in cases:
        proc = run_cli("fit", *args, "-o", out, "--quiet")
        assert_clean_failure(proc, *needles)
        assert proc.returncode == 2
        assert not out.exists()


def test_cli_defaults_are_the_fit_configs():
    """`shapehandles fit` spells its defaults out (its module must not import torch for --help): they stay FitConfig's."""
    import inspect

    from shapehandles.cli.commands.fit import main as command
    from shapehandles.fitting.pipeline import FitConfig
    from shapehandles.fitting.refine import RefineConfig

    defaults = {k: p.default for k, p in inspect.signature(command).parameters.items()}
    config = FitConfig()
    assert (defaults["max_handles"], defaults["resolution"], defaults["seed"]) == (config.max_handles, config.resolution, config.seed)
    assert defaults["steps"] == RefineConfig().steps
