"""The VAE's prior: the unbiased moment regulariser and the Gaussian mixture fitted to the codes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from _train_fixtures import make_dataset, train_tiny_vae
from shapehandles import apps, losses
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles
from shapehandles.inference import load_checkpoint
from shapehandles.models.prior import CODES_PER_COMPONENT, CodePrior, fit_mixture, low_rank
from shapehandles.train import TrainConfig


def looped_unbiased(x: torch.Tensor) -> float:
    """The U-statistic written out: pairs i != j, the trace identities one term at a time."""
    b, dim = x.shape
    sq = cross = 0.0
    for i in range(b):
        for j in range(b):
            if i != j:
                d = float(x[i] @ x[j])
                sq += d * d
                cross += d
    pairs = b * (b - 1)
    return sq / pairs - 2 * float((x * x).sum()) / b + dim + cross / pairs


@given(st.integers(2, 7), st.integers(1, 5), st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_unbiased_regulariser_matches_the_looped_formula(b, dim, seed):
    z = torch.randn(b, dim, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    got = losses.vae_regulariser(z, c=0.0, form="unbiased")
    assert math.isclose(float(got), looped_unbiased(z), rel_tol=1e-9, abs_tol=1e-9)


def test_unbiased_regulariser_has_the_population_mismatch_as_its_mean():
    """At N(0, I) the expectation is 0 even for batches much smaller than the code; at N(mu, s^2 I)
    it is ||(s^2 + c) I + mu mu^T - I||_F^2 + ||mu||^2, which the batch form cannot estimate."""
    g = torch.Generator().manual_seed(0)
    b, dim, n = 8, 32, 4000
    z = torch.randn(n, b, dim, generator=g, dtype=torch.float64)
    c = 0.01
    at_target = torch.stack([losses.vae_regulariser(zb * (1 - c) ** 0.5, c, g) for zb in z])
    assert abs(float(at_target.mean())) < 4 * float(at_target.std()) / n**0.5
    mu, s = 0.3, 0.5
    off = torch.stack([losses.vae_regulariser(zb * s + mu, c, g) for zb in z])
    m = ((s**2 + c) * torch.eye(dim) + mu**2 * torch.ones(dim, dim) - torch.eye(dim)).pow(2).sum() + dim * mu**2
    assert abs(float(off.mean()) - float(m)) < 4 * float(off.std()) / n**0.5
    batch = torch.stack([losses.vae_regulariser(zb * (1 - c) ** 0.5, c, g, form="batch") for zb in z[:50]])
    assert float(batch.min()) >= math.sqrt(dim - b + 1) - 1e-9  # rank b - 1: never near its target


def test_regulariser_gradients_are_finite_at_collapsed_codes():
    for form in ("unbiased", "batch"):
        z = torch.zeros(4, 16, requires_grad=True)
        losses.vae_regulariser(z, c=0.0, form=form).backward()
        assert torch.isfinite(z.grad).all()
    with pytest.raises(ValueError, match="unknown regulariser"):
        losses.vae_regulariser(torch.zeros(2, 2), form="kl")


def test_mixture_fit_recovers_two_separated_gaussians():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(400, 3, generator=g, dtype=torch.float64) * 0.2 + torch.tensor([2.0, 0, 0], dtype=torch.float64)
    b = torch.randn(200, 3, generator=g, dtype=torch.float64) * 0.5 - torch.tensor([2.0, 0, 0], dtype=torch.float64)
    w, mu, cov = fit_mixture(torch.cat([a, b]), 2, seed=0, iterations=200, reg=1e-6)
    order = mu[:, 0].argsort(descending=True)
    w, mu, cov = w[order], mu[order], cov[order]
    torch.testing.assert_close(w, torch.tensor([2 / 3, 1 / 3], dtype=torch.float64), atol=0.01, rtol=0)
    torch.testing.assert_close(mu, torch.stack([a.mean(0), b.mean(0)]), atol=0.02, rtol=0)
    torch.testing.assert_close(cov[0].diagonal(), a.var(0, unbiased=False), atol=0.01, rtol=0)


def test_prior_adds_the_training_noise_and_its_covariance_matches_its_samples():
    g = torch.Generator().manual_seed(2)
    codes = torch.randn(300, 4, generator=g) @ torch.tensor([[1.0, 0.5, 0, 0], [0, 0.3, 0, 0], [0, 0, 0.1, 0],
                                                            [0, 0, 0, 0.0]]) + 1.0
    prior = CodePrior(4, components=3).fit(codes, noise_var=0.01)
    assert prior.is_fitted and float(prior.weights.sum()) == pytest.approx(1.0)
    z = prior.sample(40_000, torch.Generator().manual_seed(0))
    emp = torch.cov(z.double().T)
    torch.testing.assert_close(emp, prior.covariance(), atol=0.03, rtol=0.05)
    assert float(prior.covariance()[3, 3]) == pytest.approx(0.01, rel=0.05)  # a dead direction keeps c
    cold = prior.sample(2000, torch.Generator().manual_seed(0), temperature=0.0)
    assert {tuple(r) for r in cold.round(decimals=5).tolist()} <= {tuple(r) for r in prior.means.round(decimals=5).tolist()}


def test_an_unfitted_prior_is_the_standard_normal_and_few_codes_fill_few_components():
    prior = CodePrior(3, components=4)
    z = prior.sample(5, torch.Generator().manual_seed(7), temperature=2.0)
    torch.testing.assert_close(z, 2.0 * torch.randn(5, 3, generator=torch.Generator().manual_seed(7)))
    for n, filled in ((3, 1), (2 * CODES_PER_COMPONENT + 1, 2), (100, 4)):
        prior.fit(torch.randn(n, 3, generator=torch.Generator().manual_seed(0)), noise_var=0.01)
        assert int((prior.weights > 0).sum()) == filled  # n // CODES_PER_COMPONENT, at least 1, at most K
        assert torch.isfinite(prior.sample(10, torch.Generator().manual_seed(0))).all()


@given(st.integers(3, 12), st.integers(1, 11), st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_low_rank_storage_is_exact_for_rank_r_plus_isotropic(dim, rank, seed):
    """A covariance A A^T + s^2 I with A of rank <= r comes back exactly; any other comes back
    with its top r directions and the mean of the rest (the PPCA solution), trace kept."""
    rank = min(rank, dim - 1)
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(2, dim, rank, generator=g, dtype=torch.float64)
    s2 = torch.rand(2, generator=g, dtype=torch.float64) + 0.01
    cov = a @ a.transpose(1, 2) + s2[:, None, None] * torch.eye(dim, dtype=torch.float64)
    w, rest = low_rank(cov, rank)
    torch.testing.assert_close(w @ w.transpose(1, 2) + rest[:, None, None] * torch.eye(dim, dtype=torch.float64), cov)
    b = torch.randn(1, dim, dim, generator=g, dtype=torch.float64)
    full = b @ b.transpose(1, 2) + 0.01 * torch.eye(dim, dtype=torch.float64)
    w, rest = low_rank(full, rank)
    approx = w @ w.transpose(1, 2) + rest[:, None, None] * torch.eye(dim, dtype=torch.float64)
    evals, evecs = torch.linalg.eigh(full[0])
    top = evecs[:, -rank:]
    torch.testing.assert_close(top.T @ approx[0] @ top, torch.diag(evals[-rank:]))  # the top directions kept
    assert float(torch.diagonal(approx[0]).sum()) == pytest.approx(float(evals.sum()), rel=1e-9)


def test_a_low_rank_prior_samples_its_covariance_and_matches_the_full_one_on_small_components():
    """Components of fewer codes than the rank: the low-rank prior is the full one, in K Z r floats."""
    g = torch.Generator().manual_seed(3)
    codes = torch.randn(60, 12, generator=g) * torch.linspace(1.0, 0.05, 12) + 0.5
    full = CodePrior(12, components=10).fit(codes, noise_var=0.01)
    small = CodePrior(12, components=10, rank=6).fit(codes, noise_var=0.01)  # 6 codes per component on average
    assert full.rank == 0 and small.rank == 6 and "scale_tril" not in dict(small.named_buffers())
    assert small.factors.shape == (10, 12, 6)
    torch.testing.assert_close(small.weights, full.weights)
    torch.testing.assert_close(small.means, full.means)
    z = small.sample(40_000, torch.Generator().manual_seed(0))
    torch.testing.assert_close(torch.cov(z.double().T), small.covariance(), atol=0.03, rtol=0.05)
    w, mu = small.weights.double(), small.means.double()
    centred = mu - (w[:, None] * mu).sum(0)
    brute = sum(w[k] * (small.component_covariances()[k] + torch.outer(centred[k], centred[k])) for k in range(10))
    torch.testing.assert_close(small.covariance(), brute)  # the K-free form against the component sum
    counts = torch.tensor([(full.weights[k] * len(codes)).item() for k in range(10)])
    few = counts < 6.5  # fewer codes than the rank: a sample covariance of rank < 6, stored exactly
    assert few.any()
    torch.testing.assert_close(small.component_covariances()[few], full.component_covariances()[few], atol=2e-3, rtol=0)
    assert CodePrior(12, components=2, rank=12).rank == 0  # a rank as large as the code is the full form


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("prior")
    return train_tiny_vae(make_dataset(root / "data"), root / "run", iterations=5)


def test_training_fits_the_prior_to_the_training_codes(trained):
    m = load_checkpoint(trained, device="cpu")
    assert m.prior_name == "fitted"
    data = Path(trained).parent.parent / "data"
    sets = [load_handles(p) for p in sorted((data / "shapes").glob("*.json"))]
    codes = m.encode(sets).double()
    prior = m.model.prior
    assert int((prior.weights > 0).sum()) == 1  # 4 shapes fill one of the 256 components (n // 6, at least 1)
    assert prior.rank == 16 and prior.factors.shape == (256, 64, 16)  # stored low-rank: exact here (rank 3 + cI)
    centre = (prior.weights.double()[:, None] * prior.means.double()).sum(0)
    torch.testing.assert_close(centre, codes.mean(0), atol=1e-5, rtol=0)  # EM's M-step keeps both moments
    cov = m.prior_covariance()
    want = np.cov(codes.numpy().T, bias=True) + 0.01 * np.eye(m.latent_dim)
    np.testing.assert_allclose(cov, want, atol=1e-5)
    fitted = apps.sample(m, 2, seed=3)
    standard = apps.sample(m, 2, seed=3, prior="standard")
    assert fitted[0].meta["prior"] == "fitted" and standard[0].meta["prior"] == "standard"
    assert not np.allclose(fitted[0].params, standard[0].params)
    assert np.array_equal(apps.sample(m, 2, seed=3)[1].params, fitted[1].params)


def test_a_vae_written_before_the_prior_loads_and_samples_the_standard_normal(trained, tmp_path):
    """Strip the prior's weights and fields: the file a previous version wrote. It reads as it did."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(trained), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys() if not k.startswith("model/prior.")}
    config = json.loads(meta["config"])
    del config["model"]["prior_components"], config["loss"]["vae_regulariser"]
    old = tmp_path / "old.safetensors"
    save_file(tensors, str(old), metadata={**meta, "config": json.dumps(config)})
    m = load_checkpoint(old, device="cpu")
    assert m.prior_name == "standard" and np.array_equal(m.prior_covariance(), np.eye(m.latent_dim))
    assert apps.sample(m, 1, seed=0)[0].meta["prior"] == "standard"
    with pytest.raises(ShapeHandlesError, match="no fitted prior"):
        apps.sample(m, 1, prior="fitted")
    read = TrainConfig.from_json(config)
    assert read.loss.vae_regulariser == "batch" and read.model.prior_components == 0


def test_a_vae_written_before_the_low_rank_prior_reads_its_full_factors(trained, tmp_path):
    """A checkpoint of the previous version: full Cholesky factors under ``prior.scale_tril`` and
    no ``prior_rank`` field. It loads with the full form and samples what that prior samples."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    m = load_checkpoint(trained, device="cpu")
    codes = m.encode([load_handles(p) for p in sorted((Path(trained).parent.parent / "data" / "shapes").glob("*.json"))])
    full = CodePrior(m.latent_dim, 256).fit(codes.float(), 0.01)
    with safe_open(str(trained), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys() if not k.startswith("model/prior.")}
    tensors.update({f"model/prior.{k}": v.contiguous() for k, v in full.state_dict().items()})
    config = json.loads(meta["config"])
    del config["model"]["prior_rank"]
    old = tmp_path / "old.safetensors"
    save_file(tensors, str(old), metadata={**meta, "config": json.dumps(config)})
    back = load_checkpoint(old, device="cpu")
    assert back.model.prior.rank == 0 and back.prior_name == "fitted"
    want = full.sample(3, torch.Generator().manual_seed(5))
    torch.testing.assert_close(back.model.prior.sample(3, torch.Generator().manual_seed(5)), want)
    assert TrainConfig.from_json(config).model.prior_rank == 0


def test_resuming_a_finished_run_keeps_its_prior(trained):
    from shapehandles.train import checkpoint as ckpt_io
    from shapehandles.train import run

    before = ckpt_io.load(trained).model["prior.means"].clone()
    config = TrainConfig.from_json(json.loads((trained.parent / "config.json").read_text()))
    run(config, progress=False, resume=True)
    assert torch.equal(ckpt_io.load(trained).model["prior.means"], before)


def test_bad_prior_choices_are_refused(trained):
    m = load_checkpoint(trained, device="cpu")
    with pytest.raises(ShapeHandlesError, match="unknown prior"):
        m.sample_codes(2, prior="flow")
    with pytest.raises(ShapeHandlesError, match="prior-components"):
        TrainConfig().replace(prior_components=-1).validate()
    with pytest.raises(ShapeHandlesError, match="prior-rank"):
        TrainConfig().replace(prior_rank=-1).validate()
    with pytest.raises(ShapeHandlesError, match="vae-regulariser"):
        TrainConfig().replace(vae_regulariser="kl").validate()


def test_cosine_lr_decay_follows_the_iteration_and_resumes_exactly(tmp_path):
    """--lr-decay cosine: the stage's rate is lr * (1 + cos(pi * it / n)) / 2, so a run stopped
    mid-stage and resumed ends bit-identical to an uninterrupted one."""
    from _train_fixtures import TINY
    from shapehandles.train import Trainer, preset
    from shapehandles.train import checkpoint as ckpt_io
    from shapehandles.train.data import open_dataset

    data = make_dataset(tmp_path / "data")
    kw = {**TINY, "iterations": 10, "checkpoint_every": 3, "lr_decay": "cosine", "lr": 1e-3}

    def trainer(out: Path, resume: bool = False) -> Trainer:
        cfg = preset("cuboid-ae", data=data, out=out, **kw)
        return Trainer(cfg, open_dataset(data, "train", "cuboid"), resume=resume, progress=False)

    whole = trainer(tmp_path / "whole")
    whole.run_stage(0)
    opt = whole._last_opt
    assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi * 9 / 10)))
    whole.run_stage(1)
    cut = trainer(tmp_path / "cut")
    batch = cut.stream.batch

    def stop_at_step_7(step, device="cpu"):
        if step == 7:
            raise KeyboardInterrupt
        return batch(step, device)

    cut.stream.batch = stop_at_step_7
    with pytest.raises(KeyboardInterrupt):
        cut.run_stage(0)
    assert ckpt_io.load(tmp_path / "cut").state.step == 6
    trainer(tmp_path / "cut", resume=True).fit()
    a, b = ckpt_io.load(tmp_path / "whole").model, ckpt_io.load(tmp_path / "cut").model
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ShapeHandlesError, match="lr-decay"):
        TrainConfig().replace(lr_decay="step").validate()


def test_a_spheremesh_vae_trains_fits_its_prior_and_samples_sphere_triangles(tmp_path):
    from _train_fixtures import TINY
    from shapehandles.train import preset, run

    tri = [[[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0], [0.05, 0.05, 0.05, 0, -0.5, 0, 0, -0.2, 0.3, 0, -0.2, -0.3]],
           [[0.2, 0.1, 0.1, 0, 0, 0, 0.6, 0.1, 0, 0.3, 0.4, 0]],
           [[0.1, 0.2, 0.1, 0, 0.3, 0, -0.4, 0.1, 0, 0.2, -0.4, 0.1]]]
    data = make_dataset(tmp_path / "data", shapes=tri, handle_type="sphere_triangle")
    run(preset("spheremesh-vae", data=data, out=tmp_path / "run", **{**TINY, "iterations": 3, "batch_size": 3}),
        progress=False)
    m = load_checkpoint(tmp_path / "run", device="cpu")
    assert (m.kind, m.handle_type.name, m.prior_name) == ("vae", "sphere_triangle", "fitted")
    s = apps.sample(m, 2, seed=0)
    assert s[0].type == "sphere_triangle" and s[0].params.shape == (TINY["num_handles"], 12)
