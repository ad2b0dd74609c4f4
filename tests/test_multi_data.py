"""Training on several prepared folders at once (``train --data A B``): their union, in folder order.

The union refuses folders of different handle types and a shape id held by two folders; a config or
checkpoint written when ``data`` was one folder (or null) reads as a 1-tuple (or none); the CLI writes
every folder into the run's config and checkpoint, and refuses ``-o`` equal to any of them.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from _train_fixtures import SHAPES, TINY, make_dataset
from conftest import assert_clean_failure, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from shapehandles.data.handle_dataset import HandleDataset
from shapehandles.errors import ShapeHandlesError
from shapehandles.models import checkpoint as ckpt_file
from shapehandles.train import preset
from shapehandles.train.checkpoint import check_run_folder
from shapehandles.train.config import TrainConfig
from shapehandles.train.data import open_dataset

TRIANGLES = [[[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0]], [[0.2, 0.1, 0.1, 0, 0, 0, 0.6, 0.1, 0, 0.3, 0.4, 0]]]


def prefixed(root: Path, prefix: str, shapes=SHAPES, **kw) -> Path:
    """A tiny prepared folder whose shape ids are ``<prefix>00``, ``<prefix>01``, ... (file stems)."""
    make_dataset(root, shapes=shapes, **kw)
    for f in sorted((root / "shapes").iterdir()):
        f.rename(f.with_name(prefix + f.name[len("toy"):]))
    return root


def ids(ds: HandleDataset) -> list[str]:
    return [r["id"] for r in ds.records]


def test_the_union_holds_every_folders_shapes_in_folder_order(tmp_path):
    a = prefixed(tmp_path / "a", "a", num_points=32)
    b = prefixed(tmp_path / "b", "b", shapes=SHAPES[:2], num_points=32)
    ds = open_dataset((a, b), "train", "cuboid")
    assert len(ds) == len(HandleDataset(a)) + len(HandleDataset(b)) == 6
    assert ids(ds) == ["a00", "a01", "a02", "a03", "b00", "b01"]
    assert ds.roots == (a, b) and ds.handle_type == "cuboid"
    assert ds[5]["id"] == "b01" and ds[5]["params"].shape == (2, 12)
    assert ids(HandleDataset(b)) == ids(open_dataset(b, "train", "cuboid"))  # one folder, as before


@settings(max_examples=12, deadline=None)
@given(st.lists(st.integers(1, 4), min_size=1, max_size=3))
def test_union_length_is_the_sum_and_ids_concatenate(counts):
    with tempfile.TemporaryDirectory() as d:
        roots = [prefixed(Path(d) / f"f{k}", f"f{k}_", shapes=SHAPES[:n], num_points=8) for k, n in enumerate(counts)]
        ds = HandleDataset(roots, "all")
        assert len(ds) == sum(counts)
        assert ids(ds) == [f"f{k}_{i:02d}" for k, n in enumerate(counts) for i in range(n)]


def test_mixed_handle_types_are_refused_naming_both_folders(tmp_path):
    a = prefixed(tmp_path / "cub", "c", num_points=16)
    b = prefixed(tmp_path / "tri", "t", shapes=TRIANGLES, handle_type="sphere_triangle", num_points=16)
    with pytest.raises(ShapeHandlesError, match="one handle type") as e:
        HandleDataset([a, b])
    assert str(a) in str(e.value) and str(b) in str(e.value) and "sphere_triangle" in str(e.value)


def test_a_shape_id_in_two_folders_is_refused(tmp_path):
    a, b = make_dataset(tmp_path / "a", num_points=16), make_dataset(tmp_path / "b", num_points=16)
    with pytest.raises(ShapeHandlesError, match="'toy00' is in both") as e:
        HandleDataset([a, b])
    assert f"{a} and {b}" in str(e.value)


def test_a_folder_without_the_split_is_named(tmp_path):
    a = prefixed(tmp_path / "a", "a", num_points=16)
    b = prefixed(tmp_path / "b", "b", num_points=16, split="test")
    with pytest.raises(ShapeHandlesError, match=f"{b}: no prepared shapes in split 'train'"):
        HandleDataset([a, b], "train")
    with pytest.raises(ShapeHandlesError, match="no dataset given"):
        open_dataset((), "train", None)


@pytest.mark.parametrize("written,read", [("x", (Path("x"),)), (None, ()), (["x", "y"], (Path("x"), Path("y")))])
def test_configs_with_one_folder_or_none_read_as_a_tuple(written, read):
    cfg = preset("cuboid-ae", data=Path("d"))
    nested = {**cfg.to_json(), "data": written}
    assert TrainConfig.from_json(nested).data == read
    flat = {**cfg.flat(), "data": written}  # the form before the sections
    assert TrainConfig.from_json(flat).data == read
    assert cfg.to_json()["data"] == ["d"] and TrainConfig.from_json(cfg.to_json()) == cfg
    assert preset("cuboid-ae", data="d").data == TrainConfig(data=Path("d")).data == (Path("d"),)


def test_the_run_folder_may_be_no_data_folder(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    b.mkdir()
    with pytest.raises(ShapeHandlesError, match=f"run folder {b} is the dataset folder --data {b}"):
        check_run_folder(b, (a, b), resume=False, overwrite=False)
    check_run_folder(tmp_path / "run", (a, b), resume=False, overwrite=False)


def test_cli_trains_on_two_folders_and_records_both(tmp_path):
    a = prefixed(tmp_path / "a", "a", num_points=128)
    b = prefixed(tmp_path / "b", "b", shapes=SHAPES[:2], num_points=128)
    out = tmp_path / "run"
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in {**TINY, "iterations": 2, "checkpoint_every": 2}.items()]
    p = run_cli("train", "--no-progress", "cuboid-parse", "--data", a, b, "-o", out, *flags)
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "config.json").read_text())["data"] == [str(a), str(b)]
    assert ckpt_file.read(out).config["data"] == [str(a), str(b)]
    refused = run_cli("train", "--no-progress", "cuboid-parse", "--data", a, b, "-o", b, *flags)
    assert_clean_failure(refused, "dataset folder", str(b))
    assert refused.returncode == 2 and not (b / "config.json").exists()
