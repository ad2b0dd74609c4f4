"""The set loss's choices, torch-free: the similarity and the backend that computes it.

Apart from :mod:`shapehandles.losses` so that configs and ``train --help`` name them without
importing torch; the library's default and the config's are this one constant.

Backends:

* ``torch``: the pure-torch kernels of :mod:`shapehandles.kernels`, the reference; any device.
* ``numba``: the distance fields at the shared probe points by the numba CPU kernels of
  :mod:`shapehandles.fused` (exact backward), the set losses in torch.
* ``fused``: the whole set loss (fields, ``D``, precision, coverage, backward) in numba, on the
  CPU; trains measurably differently from the other two (docs/training.md).
* ``auto``: ``numba`` for CPU tensors, ``torch`` elsewhere.
"""

from __future__ import annotations

from typing import Literal

Similarity = Literal["field", "l2"]
Backend = Literal["auto", "torch", "numba", "fused"]
BACKENDS: tuple[str, ...] = ("auto", "torch", "numba", "fused")
DEFAULT_BACKEND: Backend = "auto"
Coverage = Literal["paper", "uncovered-cost"]
"""How eq. 4 scores a target that no generated handle covers (docs/training.md, "Coverage readings")."""
COVERAGES: tuple[str, ...] = ("paper", "uncovered-cost")
Regulariser = Literal["unbiased", "batch"]
"""How the VAE's moment term is estimated (docs/training.md, "The VAE's prior"): ``batch`` from
one batch's moments as the paper writes it, ``unbiased`` without bias at any batch size."""
REGULARISERS: tuple[str, ...] = ("unbiased", "batch")
