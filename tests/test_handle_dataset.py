"""The torch Dataset over a prepared folder, its collate function, and the handle types' transforms
behind augmentation and re-framing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from shapehandles.data.handle_dataset import HandleDataset, collate_handles, rotation_y
from shapehandles.data.paths import data_root
from shapehandles.data.prepare import RecordSettings, prepare
from shapehandles.data.sources import procedural
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, load_handles, save_handles
from shapehandles.handles import get_handle_type


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    prepare(procedural.list_items(20, seed=0), RecordSettings("procedural", points=200), out, progress=False)
    return out


def test_splits_partition_the_records(prepared):
    all_ = HandleDataset(prepared, "all")
    parts = {s: HandleDataset(prepared, s) for s in ("train", "val", "test") if _has(prepared, s)}
    assert len(all_) == 20 and sum(len(d) for d in parts.values()) == 20
    ids = [r["id"] for d in parts.values() for r in d.records]
    assert sorted(ids) == sorted(r["id"] for r in all_.records)
    assert all_.handle_type == "cuboid"


def _has(root, split):
    try:
        HandleDataset(root, split)
        return True
    except ShapeHandlesError:
        return False


def test_items_match_the_records(prepared):
    ds = HandleDataset(prepared, "all")
    item = ds[3]
    assert set(item) == {"points", "params", "id", "category"}
    assert item["points"].dtype == torch.float32 and item["points"].shape == (200, 3)
    assert item["params"].dtype == torch.float32 and item["params"].shape[1] == 12
    hs = load_handles(prepared / "shapes" / f"{item['id']}.json")
    np.testing.assert_allclose(item["params"].numpy(), hs.params, atol=1e-6)
    np.testing.assert_array_equal(item["points"].numpy(), np.load(prepared / "shapes" / f"{item['id']}.points.npy"))
    assert item["category"] == hs.meta["category"]


def test_collate_pads_and_masks(prepared):
    ds = HandleDataset(prepared, "all")
    items = [ds[i] for i in range(5)]
    b = collate_handles(items)
    counts = [len(it["params"]) for it in items]
    assert b["points"].shape == (5, 200, 3) and b["params"].shape == (5, max(counts), 12)
    assert b["mask"].dtype == torch.bool and b["mask"].sum(1).tolist() == counts
    for k, it in enumerate(items):
        assert torch.equal(b["params"][k, : counts[k]], it["params"])
        assert torch.all(b["params"][k, counts[k]:] == 0)
    assert b["ids"] == [it["id"] for it in items] and b["categories"] == [it["category"] for it in items]
    loader = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate_handles)
    assert next(iter(loader))["points"].shape == (4, 200, 3)


def test_only_existing_handles_are_items(tmp_path):
    (tmp_path / "shapes").mkdir()
    p = np.tile([0, 0, 0, 0.1, 0.1, 0.1, 1, 0, 0, 0, 1, 0], (3, 1)).astype(float)
    save_handles(HandleSet("cuboid", p, np.array([1.0, 0.2, 0.9]), meta={"id": "x", "category": "c", "split": "val"}),
                 tmp_path / "shapes" / "x.json")
    np.save(tmp_path / "shapes" / "x.points.npy", np.zeros((7, 3), np.float32))
    (tmp_path / "shapes" / ".x.json.tmp123.json").write_text("{half-written")  # an interrupted write
    ds = HandleDataset(tmp_path, "val")
    assert len(ds) == 1 and ds[0]["params"].shape == (2, 12)
    with pytest.raises(ShapeHandlesError, match="no prepared shapes in split 'train'"):
        HandleDataset(tmp_path, "train")


@pytest.mark.parametrize("type_name", ["cuboid", "sphere_triangle", "superquadric"])
@pytest.mark.parametrize("a", [1.0, 0.7])
def test_transform_moves_points_and_handles_together(type_name, a):
    """Under ``x -> a R x + b`` every point's signed distance to every handle scales by ``a``;
    numpy and torch parameters give the same result (to rounding: their matmuls may differ in the last bit)."""
    ht = get_handle_type(type_name)
    g = torch.Generator().manual_seed(0)
    params = ht.from_raw(torch.rand(6, ht.num_params, generator=g, dtype=torch.float64) * 2 - 1)
    points = torch.rand(50, 3, generator=g, dtype=torch.float64) * 2 - 1
    R, b = rotation_y(1.234, torch.float64), torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    moved = ht.transform(params, R, a, b)
    before = ht.signed_distance(points[None], params[:, None])
    after = ht.signed_distance((a * points @ R.T + b)[None], moved[:, None])
    torch.testing.assert_close(after, a * before, atol=1e-9, rtol=0)
    assert not torch.allclose(moved, params)
    np.testing.assert_allclose(ht.transform(params.numpy(), R.numpy(), a, b.numpy()), moved.numpy(), rtol=0, atol=1e-12)


def test_augmented_items_are_rotated_about_y(prepared):
    torch.manual_seed(0)
    plain, aug = HandleDataset(prepared, "all"), HandleDataset(prepared, "all", augment=True)
    a, b = plain[0], aug[0]
    torch.testing.assert_close(b["points"][:, 1], a["points"][:, 1])  # heights unchanged
    torch.testing.assert_close(b["points"].norm(dim=1), a["points"].norm(dim=1), atol=1e-5, rtol=0)
    assert not torch.allclose(b["points"], a["points"])


def test_bad_roots_and_splits(tmp_path):
    with pytest.raises(ShapeHandlesError, match="no shapes/ folder"):
        HandleDataset(tmp_path)
    with pytest.raises(ShapeHandlesError, match="split must be one of"):
        HandleDataset(tmp_path, "training")


def test_data_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SHAPEHANDLES_DATA", str(tmp_path))
    assert data_root() == tmp_path
    monkeypatch.delenv("SHAPEHANDLES_DATA")
    assert data_root().parts[-2:] == ("shared", "data")
