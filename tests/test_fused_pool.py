"""The fused ``Linear -> BatchNorm -> ReLU -> max`` block against the plain modules.

Values, every gradient, running statistics (train and eval mode), channels whose batch-norm
scale is negative (the min branch), chunked searches, and the whole encoder either way.
"""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from shapehandles.models import fused_pool
from shapehandles.models.fused_pool import linear_bn_relu_max
from shapehandles.models.pointnet import PointNetEncoder


def make_block(c_in: int, c_out: int, seed: int, dtype=torch.float64) -> tuple[nn.Linear, nn.BatchNorm1d]:
    torch.manual_seed(seed)
    linear, bn = nn.Linear(c_in, c_out).to(dtype), nn.BatchNorm1d(c_out).to(dtype)
    with torch.no_grad():  # negative scales exercise the min branch
        bn.weight.copy_(torch.randn(c_out, dtype=dtype))
        bn.bias.copy_(torch.randn(c_out, dtype=dtype))
    return linear, bn


def plain(x: torch.Tensor, linear: nn.Linear, bn: nn.BatchNorm1d) -> torch.Tensor:
    b, p, c = x.shape
    return torch.relu(bn(linear(x.reshape(b * p, c)))).reshape(b, p, -1).max(dim=1).values


def run_both(b: int, p: int, c_in: int, c_out: int, seed: int, training: bool, dtype=torch.float64):
    """(fused, plain) outputs, gradients of a random objective and the BN buffers afterwards."""
    results = []
    for fn in (linear_bn_relu_max, plain):
        linear, bn = make_block(c_in, c_out, seed, dtype)
        if not training:
            with torch.no_grad():
                bn.running_mean.copy_(torch.randn(c_out, dtype=dtype))
                bn.running_var.copy_(torch.rand(c_out, dtype=dtype) + 0.1)
        bn.train(training)
        gen = torch.Generator().manual_seed(seed + 1)
        x = torch.randn(b, p, c_in, dtype=dtype, generator=gen).requires_grad_()
        weights = torch.randn(b, c_out, dtype=dtype, generator=gen)
        out = fn(x, linear, bn)
        (out * weights).sum().backward()
        grads = [x.grad, linear.weight.grad, linear.bias.grad, bn.weight.grad, bn.bias.grad]
        results.append((out.detach(), grads, [bn.running_mean.clone(), bn.running_var.clone(), bn.num_batches_tracked.clone()]))
    return results


@pytest.mark.parametrize("training", [True, False])
def test_matches_plain_block_values_gradients_and_running_stats(training):
    (out_f, g_f, s_f), (out_p, g_p, s_p) = run_both(4, 50, 16, 40, seed=0, training=training)
    assert torch.allclose(out_f, out_p, atol=1e-10)
    for a, b in zip(g_f, g_p):
        assert torch.allclose(a, b, atol=1e-9), (a - b).abs().max()
    for a, b in zip(s_f, s_p):
        assert torch.equal(a, b) if a.dtype == torch.long else torch.allclose(a, b, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(b=st.integers(1, 5), p=st.integers(2, 40), c_in=st.integers(1, 12), c_out=st.integers(1, 24), seed=st.integers(0, 10_000))
def test_matches_plain_block_for_any_shape(b, p, c_in, c_out, seed):
    (out_f, g_f, _), (out_p, g_p, _) = run_both(b, p, c_in, c_out, seed, training=True)
    assert torch.allclose(out_f, out_p, atol=1e-9)
    for a, q in zip(g_f, g_p):
        assert torch.allclose(a, q, atol=1e-8)


def test_float32_agrees_with_plain_block():
    (out_f, g_f, _), (out_p, g_p, _) = run_both(8, 256, 128, 256, seed=3, training=True, dtype=torch.float32)
    assert torch.allclose(out_f, out_p, atol=1e-4, rtol=1e-4)
    assert torch.allclose(g_f[0], g_p[0], atol=1e-4, rtol=1e-3)


def test_chunked_search_finds_the_same_points(monkeypatch):
    torch.manual_seed(5)
    x, w = torch.randn(7, 30, 5), torch.randn(9, 5)
    largest = torch.rand(9) > 0.5
    whole = fused_pool.extreme_points(x, w, largest)
    monkeypatch.setattr(fused_pool, "CHUNK_VALUES", 30 * 9 * 2)  # two sets a chunk
    assert torch.equal(fused_pool.extreme_points(x, w, largest), whole)
    h = x @ w.T
    brute = torch.where(largest, h.argmax(dim=1), h.argmin(dim=1))
    assert torch.equal(whole, brute)


def test_single_value_per_channel_is_refused_like_batch_norm():
    linear, bn = make_block(3, 4, 0)
    with pytest.raises(ValueError, match="more than 1 value per channel"):
        linear_bn_relu_max(torch.randn(1, 1, 3, dtype=torch.float64), linear, bn)


def test_encoder_fused_and_plain_paths_agree_in_training():
    outs = []
    for fused in (True, False):
        torch.manual_seed(0)
        enc = PointNetEncoder(3, 64, fused=fused).double().train()
        x = torch.randn(3, 200, 3, dtype=torch.float64, requires_grad=True)
        out = enc(x)
        out.square().sum().backward()
        outs.append((out.detach(), x.grad, enc.features[0].weight.grad, enc.features[-2].running_var.clone()))
    for a, b in zip(*outs):
        assert torch.allclose(a, b, atol=1e-9)
