"""One kernel source for torch tensors and numpy arrays: the few operations whose spelling differs.

:func:`namespace` picks the operations for an input. The torch ones are exactly the calls the
kernels made before (same values, same gradients); the numpy ones let evaluation-only callers
(``shapehandles info``'s volume) run the same kernels without importing torch. ``torch`` here
is the module, imported on first use, so a kernel module that names it stays importable
without torch.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np


class _LazyTorch:
    """The ``torch`` module, imported on first attribute access."""

    def __getattr__(self, name: str) -> Any:
        import torch as _torch

        return getattr(_torch, name)


torch: Any = _LazyTorch()


class _Torch:
    where = staticmethod(lambda c, a, b: torch.where(c, a, b))
    sqrt = staticmethod(lambda x: torch.sqrt(x))
    log = staticmethod(lambda x: torch.log(x))
    logaddexp = staticmethod(lambda a, b: torch.logaddexp(a, b))
    einsum = staticmethod(lambda eq, *xs: torch.einsum(eq, *xs))
    ones_like = staticmethod(lambda x: torch.ones_like(x))
    zeros_like = staticmethod(lambda x: torch.zeros_like(x))
    full_like = staticmethod(lambda x, v: torch.full_like(x, v))
    cross = staticmethod(lambda a, b: torch.linalg.cross(a, b, dim=-1))
    stack = staticmethod(lambda xs, dim: torch.stack(xs, dim=dim))
    cat = staticmethod(lambda xs, dim: torch.cat(xs, dim=dim))
    abs = staticmethod(lambda x: x.abs())
    square = staticmethod(lambda x: x.square())
    clamp_min = staticmethod(lambda x, m: x.clamp_min(m))
    clamp_max = staticmethod(lambda x, m: x.clamp_max(m))
    clamp = staticmethod(lambda x, lo, hi: x.clamp(lo, hi))
    sum = staticmethod(lambda x, dim, keepdim=False: x.sum(dim, keepdim=keepdim))
    all = staticmethod(lambda x, dim: x.all(dim=dim))
    amin = staticmethod(lambda x, dim: x.min(dim=dim).values)
    amax = staticmethod(lambda x, dim: x.max(dim=dim).values)
    expand_as = staticmethod(lambda x, like: x.expand_as(like))
    astype = staticmethod(lambda x, like: x.to(like.dtype))
    const = staticmethod(lambda values, like: torch.tensor(values, dtype=like.dtype, device=like.device))
    no_grad = staticmethod(lambda: torch.no_grad())


class _Numpy:
    where = staticmethod(np.where)
    sqrt = staticmethod(np.sqrt)
    log = staticmethod(np.log)
    logaddexp = staticmethod(np.logaddexp)
    einsum = staticmethod(np.einsum)
    ones_like = staticmethod(np.ones_like)
    zeros_like = staticmethod(np.zeros_like)
    full_like = staticmethod(np.full_like)
    cross = staticmethod(lambda a, b: np.cross(a, b, axis=-1))
    stack = staticmethod(lambda xs, dim: np.stack(xs, axis=dim))
    cat = staticmethod(lambda xs, dim: np.concatenate(xs, axis=dim))
    abs = staticmethod(np.abs)
    square = staticmethod(np.square)
    clamp_min = staticmethod(np.maximum)
    clamp_max = staticmethod(np.minimum)
    clamp = staticmethod(np.clip)
    sum = staticmethod(lambda x, dim, keepdim=False: x.sum(axis=dim, keepdims=keepdim))
    all = staticmethod(lambda x, dim: x.all(axis=dim))
    amin = staticmethod(lambda x, dim: x.min(axis=dim))
    amax = staticmethod(lambda x, dim: x.max(axis=dim))
    expand_as = staticmethod(lambda x, like: np.broadcast_to(x, like.shape))
    astype = staticmethod(lambda x, like: np.asarray(x).astype(like.dtype))
    const = staticmethod(lambda values, like: np.asarray(values, dtype=like.dtype))
    no_grad = staticmethod(contextlib.nullcontext)


def namespace(x: Any) -> type[_Torch] | type[_Numpy]:
    """The operations for ``x``: numpy's for a numpy array or scalar, torch's otherwise."""
    return _Numpy if isinstance(x, (np.ndarray, np.generic)) else _Torch
