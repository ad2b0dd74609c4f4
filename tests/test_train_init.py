"""``train --init``: a run starts from another model's weights (fine-tuning a shipped parser on
one's own shapes), only when the networks match, and a VAE refits its prior to the new data."""

from __future__ import annotations

import pytest
import torch
from conftest import assert_clean_failure, run_cli
from _train_fixtures import TINY, make_dataset, train_tiny_vae

from shapehandles.errors import ShapeHandlesError
from shapehandles.inference import load_checkpoint
from shapehandles.models import build_model
from shapehandles.threads import torch_threads
from shapehandles.train import checkpoint as ckpt_io
from shapehandles.train import preset, run


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("init") / "d")


@pytest.fixture(scope="module")
def parser_run(data, tmp_path_factory):
    with torch_threads():
        return run(preset("cuboid-parse", data=data, out=tmp_path_factory.mktemp("a") / "run", **TINY), progress=False)


def _weights(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_a_fine_tuned_run_starts_from_the_init_weights_and_trains_on(data, parser_run, tmp_path):
    from shapehandles.train.data import open_dataset
    from shapehandles.train.loop import Trainer

    start = _weights(load_checkpoint(parser_run, device="cpu").model)
    config = preset("cuboid-parse", data=data, out=tmp_path / "ft", init=parser_run, **{**TINY, "iterations": 2})
    with torch_threads():
        trainer = Trainer(config, open_dataset(config.data, "train", "cuboid"), progress=False)
        assert all(torch.equal(v, start[k]) for k, v in trainer.model.state_dict().items())
        trainer.fit()
    after = load_checkpoint(tmp_path / "ft", device="cpu").model.state_dict()
    assert any(not torch.equal(v, start[k]) for k, v in after.items() if v.is_floating_point())
    fresh = build_model(config.model, config.seed).state_dict()
    assert any(not torch.equal(v, start[k]) for k, v in fresh.items() if v.is_floating_point())  # the seed's differ


def test_a_network_that_differs_is_refused_by_name(data, parser_run, tmp_path):
    config = preset("cuboid-parse", data=data, out=tmp_path / "x", init=parser_run, **{**TINY, "hidden": 32})
    with pytest.raises(ShapeHandlesError, match=r"hidden=64 \(this run: 32\)"):
        ckpt_io.load_init(build_model(config.model), config)


def test_a_shipped_model_by_name_in_fp16_loads_as_fp32(tmp_path):
    from shapehandles.pretrained import shipped

    name = next(m.name for m in shipped() if m.card["handles"] == "sphere_mesh")
    config = preset("spheremesh-parse", init=name, out=tmp_path / "x")
    model = build_model(config.model)
    ckpt_io.load_init(model, config)
    ref = load_checkpoint(next(m.weights for m in shipped() if m.name == name), device="cpu").model.state_dict()
    for k, v in model.state_dict().items():
        assert v.dtype == ref[k].dtype and torch.equal(v, ref[k]), k


def test_a_vae_keeps_the_networks_and_fits_a_prior_of_its_own(data, tmp_path):
    """Even one of another size: the prior is fitted to the new data's codes when the run ends."""
    ckpt = train_tiny_vae(data, tmp_path / "vae")
    loaded = load_checkpoint(ckpt, device="cpu").model
    config = preset("cuboid-vae", data=data, out=tmp_path / "ft", init=ckpt, **{**TINY, "prior_components": 3})
    model = build_model(config.model)
    ckpt_io.load_init(model, config)
    assert loaded.prior.is_fitted and not model.prior.is_fitted and model.prior.means.shape[0] == 3
    theirs = loaded.state_dict()
    assert all(torch.equal(v, theirs[k]) for k, v in model.state_dict().items() if not k.startswith("prior."))


def test_the_cli_refuses_an_unknown_init_in_one_line(data, tmp_path):
    proc = run_cli("train", "cuboid-parse", "--data", data, "-o", tmp_path / "r", "--init", "no-such-model",
                   "--iterations", "2", "--no-progress")
    assert_clean_failure(proc, "--init no-such-model: no such file, run folder or shipped model")
    assert proc.returncode == 2 and not (tmp_path / "r" / "checkpoint.safetensors").exists()
