"""PointNet's last block, ``Linear -> BatchNorm -> ReLU -> max over points``, without its
``(B, P, C)`` activations.

The plain block writes ``B x P x C`` values (32 x 1024 x 1024 for the parser) and batch norm,
ReLU and the max each read and write them again, forward and backward: memory-bound work. Two
identities remove all of it:

* batch norm's per-channel map ``y = a h + b`` is affine and ReLU is monotone, so
  ``max_p relu(a h_p + b) = relu(a h* + b)`` with ``h*`` the largest ``h_p`` where ``a >= 0``
  and the smallest where ``a < 0``;
* the batch statistics of ``h = W x + w0`` follow from the input's:
  ``mean_h = W mean_x + w0`` and ``var_h = diag(W cov_x W^T)`` (``cov_x`` is ``C_in x C_in``).

The forward finds the extreme point of each (set, channel) in chunks, with no autograd graph,
then recomputes ``h*`` at the gathered points with autograd. Gradients reach ``x`` through those
points and through ``mean_x, cov_x``: exactly the plain block's gradients, up to rounding (and
which point wins an exact tie). Running statistics are updated as ``nn.BatchNorm1d`` does.
Under bf16 autocast only the search runs in bf16 (a near-tie may pick the runner-up point); the
statistics and ``h*`` stay fp32.
"""

from __future__ import annotations

import torch
from torch import nn

CHUNK_VALUES = 1 << 22  # h values per chunk of the extreme search (16 MB in float32)


def extreme_points(x: torch.Tensor, weight: torch.Tensor, largest: torch.Tensor) -> torch.Tensor:
    """Index ``(B, C)`` of the point maximising (``largest``) or minimising ``W x`` per set and channel."""
    b, p, _ = x.shape
    signed = torch.where(largest[:, None], weight, -weight)
    step = max(1, CHUNK_VALUES // max(1, p * weight.shape[0]))
    # (sets, C, P): the reduction runs along contiguous memory, and max(dim).indices is 4x faster
    # than argmax on this CPU (measured: 3.2 vs 14 ms for 4 x 1024 x 1024)
    return torch.cat([(signed @ x[i : i + step].transpose(1, 2)).max(dim=2).indices for i in range(0, b, step)])


def batch_moments(flat: torch.Tensor, linear: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and biased variance of ``linear(flat)`` over the rows, from ``flat``'s mean and covariance.

    Always in fp32 (or the input's wider dtype), also under autocast: bf16 statistics would
    shift every normalised value by up to 0.4 %.
    """
    with torch.autocast(device_type=flat.device.type, enabled=False):
        flat = flat.float() if flat.dtype in (torch.bfloat16, torch.float16) else flat
        mean_x = flat.mean(dim=0)
        centred = flat - mean_x
        cov_x = centred.T @ centred / flat.shape[0]
        mean_h = linear.weight @ mean_x + linear.bias
        var_h = ((linear.weight @ cov_x) * linear.weight).sum(dim=1)
        return mean_h, var_h


def update_running_stats(bn: nn.BatchNorm1d, mean: torch.Tensor, var: torch.Tensor, n: int) -> None:
    """``nn.BatchNorm1d``'s training-mode update of its running mean and (unbiased) variance."""
    with torch.no_grad():
        bn.num_batches_tracked.add_(1)
        factor = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
        bn.running_mean.mul_(1 - factor).add_(mean.detach(), alpha=factor)
        bn.running_var.mul_(1 - factor).add_(var.detach() * (n / (n - 1)), alpha=factor)


def linear_bn_relu_max(x: torch.Tensor, linear: nn.Linear, bn: nn.BatchNorm1d) -> torch.Tensor:
    """``relu(bn(linear(x))).max(dim=1)`` for ``x (B, P, C_in)`` -> ``(B, C)``, as the plain modules give."""
    b, p, c_in = x.shape
    use_batch_stats = bn.training or bn.running_mean is None
    if use_batch_stats:
        if b * p < 2:
            raise ValueError(f"Expected more than 1 value per channel when training, got input size {(b * p, c_in)}")
        mean, var = batch_moments(x.reshape(b * p, c_in), linear)
        if bn.training and bn.track_running_stats:
            update_running_stats(bn, mean, var, b * p)
    else:
        mean, var = bn.running_mean, bn.running_var
    scale = torch.rsqrt(var + bn.eps)
    shift = -scale * mean
    if bn.affine:
        scale, shift = scale * bn.weight, shift * bn.weight + bn.bias
    with torch.no_grad():
        idx = extreme_points(x.detach(), linear.weight.detach(), scale.detach() >= 0)
    picked = torch.gather(x, 1, idx[..., None].expand(b, idx.shape[1], c_in))  # (B, C, C_in)
    with torch.autocast(device_type=x.device.type, enabled=False):  # B x C values: fp32 is cheap
        h = torch.einsum("bci,ci->bc", picked.to(linear.weight.dtype), linear.weight) + linear.bias
        return torch.relu(scale * h + shift)
