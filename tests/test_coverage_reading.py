"""The ``"uncovered-cost"`` reading of eq. 4: a target that no generated handle covers is not free.

``C_u = C + sum_s prod_j (1 - e_j) max_i D(g_i, s)`` (the max held constant): checked against
the paper's reading, by hand, for the sign of its existence gradient, across the backends
(torch, numba, fused from parameters and from ``D``), and in the config.
"""

import pytest
import torch

from shapehandles import losses
from shapehandles.errors import ShapeHandlesError
from shapehandles.fused import set_losses
from shapehandles.handles import CUBOID, SPHERE_TRIANGLE
from shapehandles.kernels.similarity import probe_grid
from shapehandles.train.config import PRESETS, TrainConfig

PROBES = probe_grid(dtype=torch.float64)
U = "uncovered-cost"


def _sets(ht=CUBOID, B=3, K=7, M=5, seed=0):
    gen = torch.Generator().manual_seed(seed)
    pred_raw = torch.randn(B, K, ht.num_params, generator=gen, dtype=torch.float64)
    target = ht.from_raw(torch.tanh(torch.randn(B, M, ht.num_params, generator=gen, dtype=torch.float64)))
    e_raw = torch.randn(B, K, generator=gen, dtype=torch.float64)
    mask = torch.ones(B, M, dtype=torch.bool)
    mask[-1, 2:] = False
    if B >= 3:
        mask[0] = False  # a shape without targets
    return pred_raw, e_raw, target, mask


def _dist(seed=0):
    pred_raw, e_raw, target, mask = _sets(seed=seed)
    return losses.pairwise(CUBOID.from_raw(torch.tanh(pred_raw)), target, CUBOID, PROBES), torch.sigmoid(e_raw), mask


def test_by_hand():
    d = torch.tensor([[[3.0], [1.0], [2.0]]])  # K=3 generated, M=1 target
    e = torch.tensor([[0.5, 0.2, 0.4]])
    paper = 1 * 0.2 + 2 * 0.4 * 0.8 + 3 * 0.5 * 0.8 * 0.6
    none_exist = 0.5 * 0.8 * 0.6
    assert torch.allclose(losses.coverage(d, e, reading=U), torch.tensor(paper + 3.0 * none_exist))


def test_positive_when_nothing_exists_and_the_papers_when_everything_does():
    d, _, mask = _dist()
    zero, one = torch.zeros(d.shape[:2], dtype=d.dtype), torch.ones(d.shape[:2], dtype=d.dtype)
    assert losses.coverage(d, zero, mask).item() == 0.0  # the paper's free minimum
    farthest = (d.max(dim=1).values * mask).sum(dim=1).mean()
    assert torch.allclose(losses.coverage(d, zero, mask, reading=U), farthest)
    assert farthest > 0
    assert torch.equal(losses.coverage(d, one, mask, reading=U), losses.coverage(d, one, mask))


def test_is_the_paper_coverage_with_a_certain_farthest_handle_appended():
    """Independent of the implementation: an extra handle at each target's largest ``D``, existing
    for sure and without gradient, turns eq. 4 as written into the new reading."""
    d, e, mask = _dist(seed=1)
    e1, e2 = e.clone().requires_grad_(), e.clone().requires_grad_()
    extra = d.max(dim=1, keepdim=True).values
    paper = losses.coverage(torch.cat([d, extra], dim=1), torch.cat([e1, torch.ones_like(e1[:, :1])], dim=1), mask)
    new = losses.coverage(d, e2, mask, reading=U)
    paper.backward()
    new.backward()
    assert torch.allclose(new, paper) and torch.allclose(e2.grad, e1.grad)


def test_existence_never_raises_coverage_and_is_pulled_up_where_targets_are_uncovered():
    d, e, mask = _dist(seed=2)
    e = e.requires_grad_()
    losses.coverage(d, e, mask, reading=U).backward()
    assert (e.grad <= 1e-12).all()
    e_paper = e.detach().clone().requires_grad_()
    losses.coverage(d, e_paper, mask).backward()
    assert (e_paper.grad > 0).any()  # the paper's reading: switching the farthest handles off lowers C


def test_joint_training_on_existence_keeps_the_matching_handles():
    """P + C minimised over the existence logits alone, from nearly nothing existing: handles that
    reproduce the targets exactly come on under the new reading; under the paper's they stay off."""
    _, _, target, _ = _sets(B=1, K=1, M=3, seed=3)
    far = target.clone()
    far[..., :3], far[..., 3:6] = 0.9, 0.05  # small boxes in a corner of the probe grid
    d = losses.pairwise(torch.cat([target, far], dim=1), target, CUBOID, PROBES)  # handles 0-2 match the targets
    result = {}
    for reading in ("paper", U):
        logits = torch.full((1, 6), -4.0, dtype=torch.float64, requires_grad=True)
        opt = torch.optim.Adam([logits], lr=0.1)
        for _ in range(100):
            opt.zero_grad()
            e = torch.sigmoid(logits)
            (losses.precision(d, e) + losses.coverage(d, e, reading=reading)).backward()
            opt.step()
        result[reading] = torch.sigmoid(logits).detach()[0]
    assert (result[U][:3] > 0.9).all() and (result[U][3:] < 0.1).all()
    assert (result["paper"] < 0.1).all()


def _terms(ht, backend, kind, pred_raw, e_raw, target, mask):
    pred_raw, e_raw = pred_raw.clone().requires_grad_(), e_raw.clone().requires_grad_()
    pred, e = ht.from_raw(torch.tanh(pred_raw)), torch.sigmoid(e_raw)
    p, c = losses.reconstruction_terms(pred, e, target, ht, PROBES, mask, kind, backend=backend, reading=U)
    (2.0 * p + 3.0 * c).backward()
    return p.detach(), c.detach(), pred_raw.grad, e_raw.grad


@pytest.mark.parametrize("ht", [CUBOID, SPHERE_TRIANGLE], ids=lambda h: h.name)
@pytest.mark.parametrize("kind", ["field", "l2"])
@pytest.mark.parametrize("sizes", [(3, 7, 5), (2, 1, 4), (2, 30, 9)])
def test_backends_agree(ht, kind, sizes):
    """Values and gradients; ``fused`` with ``field`` runs the kernels from parameters, with ``l2`` from ``D``."""
    inputs = _sets(ht, *sizes)
    want = _terms(ht, "torch", kind, *inputs)
    assert want[1] > losses.reconstruction_terms(
        ht.from_raw(torch.tanh(inputs[0])), torch.sigmoid(inputs[1]), inputs[2], ht, PROBES, inputs[3], kind, "torch"
    )[1]
    for backend in ("numba", "auto", "fused"):
        for g, w in zip(_terms(ht, backend, kind, *inputs), want):
            assert torch.allclose(g, w, rtol=1e-9, atol=1e-9), (backend, (g - w).abs().max())


def test_fused_with_nan_gives_nan_without_crashing():
    pred_raw, e_raw, target, mask = _sets()
    pred = CUBOID.from_raw(torch.tanh(pred_raw))
    pred[1, 2, 0] = float("nan")
    p, c = set_losses.field_terms(CUBOID, pred, torch.sigmoid(e_raw), target, PROBES, mask, reading=U)
    assert torch.isnan(p) and torch.isnan(c)


def test_unknown_reading_is_refused():
    d, e, mask = _dist()
    for fn in (lambda: losses.coverage(d, e, mask, reading="bogus"), lambda: set_losses.set_terms(d, e, mask, "bogus")):
        with pytest.raises(ValueError, match="unknown coverage reading"):
            fn()


def test_every_preset_defaults_to_the_paper_and_takes_the_option():
    for name, cfg in PRESETS.items():
        assert cfg.loss.coverage == "paper", name
        assert cfg.replace(coverage=U).validate().loss.coverage == U


def test_old_configs_read_with_the_papers_reading_and_a_bad_one_is_refused():
    nested = PRESETS["ablation-joint"].to_json()
    del nested["loss"]["coverage"]
    assert TrainConfig.from_json(nested).loss.coverage == "paper"
    flat = PRESETS["ablation-joint"].flat()
    del flat["coverage"]
    assert TrainConfig.from_json(flat).loss.coverage == "paper"
    nested["loss"]["coverage"] = "bogus"
    with pytest.raises(ShapeHandlesError, match="unknown --coverage 'bogus'"):
        TrainConfig.from_json(nested)


def test_joint_training_from_nothing_existing_turns_handles_on(tmp_path):
    """The real loop (``ablation-joint``, a few updates from every existence near 0): under the new
    reading the most likely handle of each shape rises, under the paper's it sinks."""
    from _train_fixtures import TINY, make_dataset

    from shapehandles.train import Trainer, preset
    from shapehandles.train.data import open_dataset

    data = make_dataset(tmp_path / "data")
    peak = {}
    for reading in ("paper", U):
        cfg = preset("ablation-joint", data=data, out=tmp_path / reading, coverage=reading,
                     **{**TINY, "iterations": 10})
        t = Trainer(cfg, open_dataset(cfg.data, cfg.split, cfg.model.handle_type), progress=False)
        last = t.model.decoder.existence_branch[-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.fill_(-4.0)
        t.fit()
        batch = t.stream.batch(0)
        with torch.no_grad():
            _, _, e = t.model(batch["params"], batch["mask"])
        peak[reading] = e.max(dim=1).values.mean().item()
    start = torch.sigmoid(torch.tensor(-4.0)).item()
    assert peak[U] > start > peak["paper"], peak
