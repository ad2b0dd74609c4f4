"""Networks: tensor shapes, masks for variable set sizes, existence starting at 1, model size."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from shapehandles.handles import get_handle_type
from shapehandles.models import (
    EXISTENCE_INIT_LOGIT, HandleModel, PointNetEncoder, SetDecoder, build_model, model_size_bytes,
)
from shapehandles.train import PRESETS

torch.set_num_threads(1)  # the test machine's 2 cores are shared; tiny ops only get slower with threads


@pytest.mark.parametrize("kind,latent", [("parser", 1024), ("autoencoder", 512), ("vae", 256)])
@pytest.mark.parametrize("handle_type,n", [("cuboid", 30), ("sphere_triangle", 50)])
def test_shapes_of_the_paper_networks(kind, latent, handle_type, n):
    m = HandleModel(kind, handle_type, n, latent)
    d = get_handle_type(handle_type).num_params
    x = torch.rand(3, 1024, 3) * 2 - 1 if kind == "parser" else torch.rand(3, 5, d)
    mask = None if kind == "parser" else torch.tensor([[1, 1, 1, 1, 1], [1, 1, 0, 0, 0], [1, 0, 0, 0, 0]]).bool()
    z, params, existence = m(x, mask)
    assert z.shape == (3, latent) and params.shape == (3, n, d) and existence.shape == (3, n)
    assert existence.min() >= 0 and existence.max() <= 1


def test_decoder_outputs_are_valid_handles():
    for name in ("cuboid", "sphere_triangle"):
        ht = get_handle_type(name)
        dec = SetDecoder(16, name, 10)
        params, _ = dec(torch.randn(6, 16) * 10)  # large codes saturate tanh
        assert ht.validate(params.detach().reshape(-1, ht.num_params).double().numpy()) is None
        if name == "cuboid":
            assert params[..., 3:6].min() > 0  # half-extents positive
            assert params[..., 0:3].abs().max() <= 1  # centres in the canonical cube


@pytest.mark.parametrize("train_mode", [True, False])
def test_existence_starts_at_one_for_every_input(train_mode):
    dec = SetDecoder(32, "cuboid", 30).train(train_mode)
    if not train_mode:  # give batch norm non-trivial running statistics first
        dec.train()(torch.randn(8, 32) * 3)
        dec.eval()
    _, e = dec(torch.randn(8, 32) * 5)
    expected = torch.sigmoid(torch.tensor(EXISTENCE_INIT_LOGIT))
    assert torch.allclose(e, expected.expand_as(e)) and expected > 0.9998
    last = dec.existence_branch[-1]
    assert torch.count_nonzero(last.weight) == 0


def test_existence_is_trainable_from_its_start():
    """A float32 sigmoid that is exactly 1 has zero gradient; ours must still learn."""
    dec = SetDecoder(8, "cuboid", 4)
    _, e = dec(torch.randn(4, 8))
    e.sum().backward()
    assert dec.existence_branch[-1].weight.grad.abs().sum() > 0
    assert dec.existence_branch[-1].bias.grad.abs().min() > 0


def brute_masked_encode(enc: PointNetEncoder, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Reference: encode every set on its own real elements (eval mode: per-element MLP)."""
    return torch.stack([enc(x[i : i + 1, mask[i]]) for i in range(len(x))])[:, 0]


def test_masked_encoder_ignores_padding_and_matches_per_set_encoding():
    torch.manual_seed(0)
    enc = PointNetEncoder(12, 32)
    x = torch.randn(4, 6, 12)
    mask = torch.tensor([[1] * 6, [1] * 3 + [0] * 3, [1] + [0] * 5, [1] * 5 + [0]]).bool()
    enc.train()
    a = enc(x, mask)
    junk = x.clone()
    junk[~mask] = 1e3 * torch.randn(int((~mask).sum()), 12)
    b = enc(junk, mask)
    assert torch.equal(a, b)  # padding enters neither batch-norm statistics nor the max
    enc.eval()
    assert torch.allclose(enc(x, mask), brute_masked_encode(enc, x, mask), atol=1e-6)


def test_encoder_is_permutation_invariant():
    enc = PointNetEncoder(3, 64).eval()
    x = torch.randn(2, 100, 3)
    perm = torch.randperm(100)
    assert torch.allclose(enc(x), enc(x[:, perm]), atol=1e-6)


def test_empty_set_in_a_batch_is_refused():
    enc = PointNetEncoder(12, 8)
    with pytest.raises(ValueError, match="at least one element"):
        enc(torch.randn(2, 3, 12), torch.tensor([[1, 1, 0], [0, 0, 0]]).bool())


def test_preset_models_are_under_the_papers_10_mb():
    sizes = {name: model_size_bytes(build_model(cfg.model)) for name, cfg in PRESETS.items()}
    assert all(s < 10e6 for s in sizes.values()), sizes  # a VAE's prior included (256 x 256 x 16 floats)
    nets = {name: model_size_bytes(build_model(dataclasses.replace(cfg.model, prior_components=0)))
            for name, cfg in PRESETS.items()}
    assert nets["cuboid-parse"] > nets["cuboid-ae"] > nets["cuboid-vae"]  # 1024 / 512 / 256-d codes


def test_build_model_is_seeded_and_leaves_global_rng_alone():
    cfg = PRESETS["cuboid-vae"]
    state = torch.get_rng_state()
    a, b = build_model(cfg.model, cfg.seed), build_model(cfg.model, cfg.seed)
    assert torch.equal(torch.get_rng_state(), state)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)


def test_decode_is_differentiable_in_the_code():
    m = HandleModel("vae", "cuboid", 30, 256).eval()
    z = torch.randn(2, 256, requires_grad=True)
    params, e = m.decode(z)
    (params.sum() + e.sum()).backward()
    assert z.grad is not None and z.grad.abs().sum() > 0
