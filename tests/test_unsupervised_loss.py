"""The unsupervised parsers' geometry and loss: surface samples, zero on an exact parse, references."""

from __future__ import annotations

import pytest
import torch

from shapehandles.handles import get_handle_type
from shapehandles.kernels import surface
from shapehandles.unsupervised_losses import EMPTY_COST, unsupervised_terms

torch.set_num_threads(1)

TYPES = ("cuboid", "superquadric")
# A "table": a top and two legs, one leg turned about z (cuboid layout), plus superquadric exponents.
BOXES = torch.tensor([
    [0.0, 0.5, 0.0, 0.6, 0.05, 0.4, 1, 0, 0, 0, 1, 0],
    [-0.5, 0.0, 0.0, 0.05, 0.45, 0.05, 1, 0, 0, 0, 1, 0],
    [0.5, 0.0, 0.1, 0.05, 0.45, 0.08, 0, 1, 0, -1, 0, 0],
])
EXPONENTS = torch.tensor([[0.3, 0.5], [1.0, 1.0], [0.2, 1.5]])


def primitives(name: str) -> torch.Tensor:
    return BOXES.clone() if name == "cuboid" else torch.cat([BOXES, EXPONENTS], dim=-1)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def own_surface_points(params: torch.Tensor, name: str, n: int = 4000) -> torch.Tensor:
    """``n`` points on the primitives' own surfaces, drawn by area (the loss's own weights)."""
    u = surface.unit_cube_surface(400, gen(1))
    y = surface.SAMPLERS[name](params, u).reshape(-1, 3)
    w = surface.face_weights(params[..., 3:6], 400).flatten()
    return y[torch.multinomial(w, n, replacement=True, generator=gen(2))]


def terms(points, params, existence, name, beta=0.0, seed=3):
    return unsupervised_terms(points, params, existence, get_handle_type(name), 8, beta, gen(seed))


def shape_loss(t: dict) -> float:
    return float(t["points_to_primitives"] + t["primitives_to_points"])


@pytest.mark.parametrize("name", TYPES)
def test_surface_samples_lie_on_the_surface(name):
    params = primitives(name)
    y = surface.SAMPLERS[name](params, surface.unit_cube_surface(50, gen(0)))  # (3, 300, 3)
    d = get_handle_type(name).signed_distance(y, params)
    assert d.abs().max() < 1e-5
    assert (y - params[:, None, :3]).abs().amax(dim=(1, 2)).min() > 0.04  # spread, not at the centre


def test_unit_cube_samples_and_face_weights():
    u = surface.unit_cube_surface(5, gen(0))
    assert u.shape == (30, 3) and (u.abs().amax(-1) == 1).all()
    for f in range(6):  # face f = axis f // 2, sign + then -
        assert (u[5 * f : 5 * f + 5, f // 2] == (-1.0 if f % 2 else 1.0)).all()
    w = surface.face_weights(torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]), 5)
    assert torch.allclose(w.sum(-1), torch.ones(2))
    face = w[0].reshape(6, 5).sum(-1)  # areas 2*3, 1*3, 1*2 each twice, of 22
    assert torch.allclose(face, torch.tensor([6, 6, 3, 3, 2, 2]) / 22.0)


@pytest.mark.parametrize("name", TYPES)
def test_surface_batched_matches_looped(name):
    ht = get_handle_type(name)
    params = ht.from_raw(torch.rand(2, 5, ht.num_params, generator=gen(4)) * 2 - 1)
    u = surface.unit_cube_surface(7, gen(5))
    batched = surface.SAMPLERS[name](params, u)
    looped = torch.stack([torch.stack([surface.SAMPLERS[name](p, u) for p in row]) for row in params])
    assert torch.allclose(batched, looped, atol=1e-6)


def reference_terms(points, params, existence, name, per_face, beta, seed):
    """The loss written per shape, per point and per primitive with plain loops and ``torch.cdist``."""
    ht = get_handle_type(name)
    u = surface.unit_cube_surface(per_face, gen(seed))
    a, b, c = [], [], []
    for x, p, e in zip(points, params, existence):
        per_point = []
        for xi in x:
            d = torch.stack([ht.signed_distance(xi[None], pk)[0] for pk in p]).square()
            order = d.argsort()
            survive, expect = torch.ones(()), torch.zeros(())
            for k in order:
                expect = expect + survive * e[k] * d[k]
                survive = survive * (1 - e[k])
            per_point.append(expect + survive * EMPTY_COST)
        a.append(torch.stack(per_point).mean())
        prim = [e[k] * (surface.face_weights(pk[3:6], per_face) * torch.cdist(surface.SAMPLERS[name](pk, u), x)
                        .min(dim=-1).values.square()).sum() for k, pk in enumerate(p)]
        b.append(torch.stack(prim).mean())
        c.append((1 - e.sum()).clamp_min(0) + beta * e.sum().sqrt())
    return {"points_to_primitives": torch.stack(a).mean(), "primitives_to_points": torch.stack(b).mean(),
            "parsimony": torch.stack(c).mean()}


@pytest.mark.parametrize("name", TYPES)
def test_loss_batched_matches_a_looped_reference_with_its_gradients(name):
    ht = get_handle_type(name)
    raw = (torch.rand(2, 4, ht.num_params, generator=gen(6)) * 2 - 1).requires_grad_(True)
    logits = torch.randn(2, 4, generator=gen(7)).requires_grad_(True)
    points = torch.rand(2, 30, 3, generator=gen(8)) * 1.4 - 0.7
    grads = []
    for fn in (lambda *a: unsupervised_terms(*a[:3], ht, 3, 0.1, gen(9)), lambda *a: reference_terms(*a, name, 3, 0.1, 9)):
        t = fn(points, ht.from_raw(raw), logits.sigmoid())
        total = sum(t.values())
        grads.append((t, torch.autograd.grad(total, (raw, logits))))
    (t1, g1), (t2, g2) = grads
    for k in t1:
        assert torch.allclose(t1[k], t2[k], rtol=1e-4, atol=1e-6), k
    for a, b in zip(g1, g2):
        assert torch.allclose(a, b, rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("name", TYPES)
def test_loss_is_near_zero_on_the_primitives_own_surfaces_and_grows_when_one_is_removed_or_moved(name):
    params = primitives(name)
    points = own_surface_points(params, name)[None]
    ones = torch.ones(1, 3)
    exact = terms(points, params[None], ones, name)
    assert exact["points_to_primitives"] < 1e-10  # every point lies on a surface
    assert shape_loss(exact) < 2e-3  # the surface samples' nearest points are ~0.03 apart
    removed = ones.clone()
    removed[0, 2] = 0.0
    moved = params.clone()
    moved[2, 1] += 0.3
    assert shape_loss(terms(points, params[None], removed, name)) > 20 * shape_loss(exact)
    assert shape_loss(terms(points, moved[None], ones, name)) > 20 * shape_loss(exact)


def test_an_empty_set_pays_the_empty_cost_and_parsimony_wants_one_primitive():
    points = own_surface_points(BOXES, "cuboid", 200)[None]
    t = terms(points, BOXES[None], torch.zeros(1, 3), "cuboid")
    assert torch.isclose(t["points_to_primitives"], torch.tensor(EMPTY_COST))
    assert t["primitives_to_points"] == 0 and t["parsimony"] == 1.0


@pytest.mark.parametrize("name", TYPES)
def test_gradients_are_finite_at_degenerate_primitives(name):
    params = primitives(name)
    params[:, 3:6] = 0.0  # zero size
    params[0, 6:12] = 0.0  # and a zero rotation
    if name == "superquadric":
        params[1, 12:14] = 0.0  # exponents at 0
    params.requires_grad_(True)
    existence = torch.tensor([[0.0, 0.5, 1.0]], requires_grad=True)
    t = terms(own_surface_points(BOXES, "cuboid", 300)[None], params[None], existence, name, beta=0.01)
    total = sum(t.values())
    total.backward()
    assert torch.isfinite(total) and torch.isfinite(params.grad).all() and torch.isfinite(existence.grad).all()
    assert params.grad[:, :3].abs().sum() > 0  # the centres still move
