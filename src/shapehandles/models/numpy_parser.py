"""The parser network's forward pass in numpy, for inference without importing torch.

``import torch`` alone takes about 2 s here, most of a ``shapehandles parse``; the parser in eval
mode is only matrix products, so numpy computes it from the checkpoint's weights in milliseconds.
The steps are :class:`~shapehandles.models.handle_model.HandleModel`'s: per point ``Linear ->
BatchNorm -> ReLU`` blocks (batch norm with its running statistics, as in eval mode), a max over
the points, then each decoder branch's blocks and last layer, tanh and the handle type's
``from_raw`` for the parameters, a sigmoid for existence. Float32 throughout, as the torch model
runs; ``tests/test_numpy_parser.py`` holds it to that model.
"""

from __future__ import annotations

import numpy as np

from shapehandles.errors import ShapeHandlesError
from shapehandles.handles import get_handle_type
from shapehandles.models.config import ModelConfig

BN_EPS = 1e-5  # nn.BatchNorm1d's default, which every batch norm of the networks uses


class NumpyParser:
    """``(B, P, 3)`` float32 points -> ``params (B, N, D)``, ``existence (B, N)``, from a parser's
    state dict (``encoder.*``, ``decoder.*`` as :class:`HandleModel` names them)."""

    def __init__(self, config: ModelConfig, weights: dict[str, np.ndarray]) -> None:
        if config.kind != "parser":
            raise ShapeHandlesError(f"a {config.kind} network encodes handle sets; only a parser runs in numpy")
        self.config = config
        self.handle_type = get_handle_type(config.handle_type)
        w = {k: np.asarray(v, dtype=np.float32) for k, v in weights.items()}
        try:
            self.encoder = _blocks(w, "encoder.features")
            self.params = _blocks(w, "decoder.params_branch.0"), _linear(w, "decoder.params_branch.1")
            self.existence = _blocks(w, "decoder.existence_branch.0"), _linear(w, "decoder.existence_branch.1")
        except KeyError as e:
            raise ShapeHandlesError(f"the weights are not a parser's (no {e.args[0]})") from None
        n, d = config.num_handles, self.handle_type.num_params
        if not self.encoder or self.encoder[0][0].shape[0] != 3:
            raise ShapeHandlesError("the weights are not a parser's (its encoder does not take 3-D points)")
        if self.params[1][1].shape != (n * d,) or self.existence[1][1].shape != (n,):
            raise ShapeHandlesError(f"the weights do not decode {n} {config.handle_type} handles as the config says")

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(points, dtype=np.float32)
        b, p, _ = x.shape
        code = _run(self.encoder, x.reshape(b * p, 3)).reshape(b, p, -1).max(axis=1)
        (hidden, last), n = self.params, self.config.num_handles
        raw = np.tanh(_affine(_run(hidden, code), last)).reshape(b, n, -1)
        hidden, last = self.existence
        logits = _affine(_run(hidden, code), last)
        return self._from_raw(raw), 0.5 * (1.0 + np.tanh(0.5 * logits))  # a sigmoid that cannot overflow

    def _from_raw(self, raw: np.ndarray) -> np.ndarray:
        """The handle type's ``from_raw`` on numpy, or through torch for a registered type written
        for tensors only (the built-in types take both)."""
        try:
            return np.asarray(self.handle_type.from_raw(raw), dtype=np.float32)
        except TypeError:
            import torch

            return self.handle_type.from_raw(torch.from_numpy(raw)).numpy()


Linear = tuple[np.ndarray, np.ndarray]  # (W^T (in, out), bias (out,))
Block = tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]  # a Linear and its batch norm


def _linear(w: dict[str, np.ndarray], prefix: str) -> Linear:
    return np.ascontiguousarray(w[f"{prefix}.weight"].T), w[f"{prefix}.bias"]


def _blocks(w: dict[str, np.ndarray], prefix: str) -> list[Block]:
    """The ``Linear -> BatchNorm1d -> ReLU`` triples of :func:`shapehandles.models.pointnet.mlp` under ``prefix``."""
    out, i = [], 0
    while f"{prefix}.{i}.weight" in w:
        bn = {k: w[f"{prefix}.{i + 1}.{k}"] for k in ("weight", "bias", "running_mean", "running_var")}
        out.append((*_linear(w, f"{prefix}.{i}"), bn))
        i += 3
    return out


def _affine(x: np.ndarray, layer: Linear) -> np.ndarray:
    return x @ layer[0] + layer[1]


def _run(blocks: list[Block], x: np.ndarray) -> np.ndarray:
    for weight_t, bias, bn in blocks:
        h = (_affine(x, (weight_t, bias)) - bn["running_mean"]) / np.sqrt(bn["running_var"] + np.float32(BN_EPS))
        x = np.maximum(h * bn["weight"] + bn["bias"], np.float32(0.0))
    return x
