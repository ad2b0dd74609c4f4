"""Mixed precision for the networks: bf16 autocast where the hardware runs it fast.

``auto`` picks bf16 for the point-cloud parser on CPUs with AMX or AVX-512-BF16 (matrix products
several times faster than fp32 there: 2.4 vs 17.6 ms for the PointNet pool's search on this CPU)
and on GPUs that support it, fp32 elsewhere. The auto-encoders' networks see 30 handles, not 1024
points: they are a small part of their step, so ``auto`` keeps them fp32 (bf16 only loses digits). Only the networks run under autocast; the set losses, the regulariser and the
optimiser stay fp32 (the decoder's last layers run in fp32 so handle parameters are not rounded).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

from shapehandles.train.config import Precision  # defined torch-free there, for train --help


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU executes bf16 matrix products natively (AMX tiles or AVX-512-BF16)."""
    try:
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    except AttributeError:  # an older torch without the probes: assume not
        return False


def resolve(setting: Precision, device: torch.device, large_inputs: bool = True) -> torch.dtype | None:
    """The autocast dtype for ``setting`` on ``device`` (``None``: plain fp32); ``auto`` needs
    ``large_inputs`` (the networks' work dominates the step) as well as fast bf16."""
    if setting == "fp32" or (setting == "auto" and not large_inputs):
        return None
    if device.type == "cuda":
        fast = torch.cuda.is_bf16_supported()
    else:
        fast = device.type == "cpu" and cpu_has_fast_bf16()
    if setting == "bf16" or fast:
        return torch.bfloat16
    return None


@contextlib.contextmanager
def autocast(device: torch.device, dtype: torch.dtype | None) -> Iterator[None]:
    """``torch.autocast`` for ``dtype`` on ``device``, or nothing when ``dtype`` is ``None``."""
    if dtype is None:
        yield
        return
    with torch.autocast(device_type=device.type, dtype=dtype):
        yield
