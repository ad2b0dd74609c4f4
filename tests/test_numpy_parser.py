"""The parser's numpy forward pass (``shapehandles parse`` without torch) against the torch model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from shapehandles.data.meshes import sample_surface
from shapehandles.data.procedural import generate
from shapehandles.errors import ShapeHandlesError
from shapehandles.inference import load_checkpoint
from shapehandles.inference_numpy import load_parser
from shapehandles.models import ModelConfig, build_model
from shapehandles.models.numpy_parser import NumpyParser
from shapehandles.pretrained import shipped


def _random_parser(handle_type: str, seed: int) -> tuple[ModelConfig, torch.nn.Module]:
    """A small parser in eval mode whose batch norms hold random running statistics and whose
    existence branch is input-dependent, so every term of the forward pass matters."""
    config = ModelConfig(kind="parser", handle_type=handle_type, num_handles=7, latent_dim=64, hidden=32, num_points=128)
    model = build_model(config, seed=seed).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.normal_(0.0, 0.3, generator=g)
                m.running_var.uniform_(0.2, 2.0, generator=g)
                m.weight.normal_(1.0, 0.3, generator=g)
                m.bias.normal_(0.0, 0.3, generator=g)
        model.decoder.existence_branch[-1].weight.normal_(0.0, 0.5, generator=g)
        model.decoder.existence_branch[-1].bias.zero_()
    return config, model


@pytest.mark.parametrize("handle_type", ["cuboid", "sphere_triangle", "superquadric"])
def test_numpy_forward_matches_the_torch_model(handle_type):
    config, model = _random_parser(handle_type, seed=3)
    net = NumpyParser(config, {k: v.numpy() for k, v in model.state_dict().items()})
    x = np.random.default_rng(0).uniform(-1, 1, size=(3, config.num_points, 3)).astype(np.float32)
    with torch.no_grad():
        _, params, existence = model(torch.from_numpy(x))
    p, e = net(x)
    assert p.dtype == np.float32 and p.shape == tuple(params.shape) and e.shape == tuple(existence.shape)
    np.testing.assert_allclose(p, params.numpy(), atol=2e-5)
    np.testing.assert_allclose(e, existence.numpy(), atol=2e-5)
    assert 0.05 < e.mean() < 0.95 and e.std() > 0.01  # existence really varies


def test_every_shipped_model_parses_as_its_torch_model_does():
    s = generate("chair", 4)
    points = sample_surface(s.vertices, s.faces, 5000, seed=1)
    models = shipped()
    assert models
    for m in models:
        fast, slow = load_parser(m.weights).parse_points(points, seed=2), load_checkpoint(m.weights).parse_points(points, seed=2)
        assert fast.handle_type == slow.handle_type and fast.meta == slow.meta, m.name
        np.testing.assert_allclose(fast.params, slow.params, atol=1e-4, err_msg=m.name)
        np.testing.assert_allclose(fast.existence, slow.existence, atol=1e-4, err_msg=m.name)
        np.testing.assert_array_equal(fast.frame.center, slow.frame.center)
        assert fast.frame.scale == slow.frame.scale


def test_weights_that_do_not_fit_the_config_are_refused():
    config, model = _random_parser("cuboid", seed=0)
    state = {k: v.numpy() for k, v in model.state_dict().items()}
    with pytest.raises(ShapeHandlesError, match="do not decode 8 cuboid handles"):
        NumpyParser(ModelConfig(**{**config.__dict__, "num_handles": 8}), state)
    with pytest.raises(ShapeHandlesError, match="not a parser's"):
        NumpyParser(config, {k: v for k, v in state.items() if not k.startswith("decoder.existence")})
    with pytest.raises(ShapeHandlesError, match="only a parser"):
        NumpyParser(ModelConfig(**{**config.__dict__, "kind": "autoencoder"}), state)

