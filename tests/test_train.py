"""Training: overfitting, what alternating stage 2 does, determinism, configs, the train command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from _train_fixtures import SHAPES, TINY, make_dataset

from shapehandles import losses
from shapehandles.errors import ShapeHandlesError
from shapehandles.kernels.similarity import probe_grid
from shapehandles.loss_kinds import DEFAULT_BACKEND
from shapehandles.train import PRESETS, Trainer, preset, run
from shapehandles.train.data import ShapeStream, open_dataset

torch.set_num_threads(1)  # the test machine's 2 cores are shared; tiny ops only get slower with threads
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("toy") / "data")


def trainer(data: Path, out: Path, name: str = "cuboid-ae", **kw) -> Trainer:
    cfg = preset(name, data=data, out=out, **{**TINY, **kw})
    return Trainer(cfg, open_dataset(cfg.data, cfg.split, cfg.model.handle_type), progress=False)


def rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def train_mode_outputs(t: Trainer):
    """Coverage / existence / distances on the whole toy set, as training sees it (train mode)."""
    batch = t.stream.batch(0)
    order = torch.tensor([int(i[3:]) for i in batch["ids"]])
    assert sorted(order.tolist()) == list(range(len(SHAPES)))
    with torch.no_grad():
        x, mask = (batch["points"], None) if t.model.kind == "parser" else (batch["params"], batch["mask"])
        _, params, e = t.model(x, mask)
        dist = losses.pairwise(params, batch["params"], t.handle_type, probe_grid(4))
    return losses.coverage(dist, e, batch["mask"]).item(), e, dist, batch["mask"]


def test_overfitting_a_few_shapes_reaches_near_zero_coverage(data, tmp_path):
    out = run(preset("cuboid-parse", data=data, out=tmp_path / "r", **{**TINY, "iterations": 150}), progress=False)
    log = rows(out)
    first = log[0]["coverage"]
    stage1_end = [r for r in log if r["stage"] == "params"][-1]["coverage"]
    assert first > 10
    assert stage1_end < 0.03 * first, (first, stage1_end)
    assert log[-1]["coverage"] < 0.05 * first  # stage 2 keeps it
    assert (out / "loss_curve.png").stat().st_size > 1000 and (out / "checkpoint.safetensors").exists()
    assert json.loads((out / "config.json").read_text())["preset"] == "cuboid-parse"


def test_alternating_stage2_switches_off_extra_handles_and_keeps_coverage(data, tmp_path):
    # The claim needs stage 1 to fit the toy set; which seeds do depends on the CPU's rounding, so
    # the first seed whose stage 1 fits (coverage < 0.05, at most 3 tries) is the one tested.
    for seed in range(3):
        t = trainer(data, tmp_path / f"r{seed}", iterations=400, seed=seed)
        e0 = t.model(t.stream.batch(0)["params"], t.stream.batch(0)["mask"])[2]
        t.run_stage(0)
        c1, e1, dist, mask = train_mode_outputs(t)
        if c1 < 0.05:
            break
    assert c1 < 0.05, f"stage 1 fitted the toy set under none of 3 seeds (coverage {c1:.3f})"
    assert torch.allclose(e1, e0)  # stage 1 leaves g_e at its all-ones start
    # Handles that are nobody's nearest are extras (duplicates or strays): stage 1 ignores them.
    nearest = torch.zeros_like(e1, dtype=torch.bool)
    for b in range(len(e1)):
        nearest[b, dist[b][:, mask[b]].argmin(dim=0)] = True
    assert (~nearest).sum() > len(e1) * 3
    t.run_stage(1)
    t.finish()
    c2, e2, _, _ = train_mode_outputs(t)
    assert e2[~nearest].mean() < 0.3, e2
    n_exist = (e2 > 0.5).sum(dim=1)
    n_target = mask.sum(dim=1)
    assert (n_exist - n_target).abs().sum() <= 2, (n_exist, n_target)
    assert c2 < max(1.5 * c1, c1 + 0.2), (c1, c2)


def test_joint_and_l2_switches_change_what_is_trained(data, tmp_path):
    j = run(preset("ablation-joint", data=data, out=tmp_path / "j", **{**TINY, "iterations": 5}), progress=False)
    stages = {r["stage"] for r in rows(j)}
    assert stages == {"joint"} and rows(j)[-1]["step"] == 10  # 2 x iterations in one stage
    cfg = preset("ablation-l2", data=data, out=tmp_path / "l", **TINY)
    t = Trainer(cfg, open_dataset(data, "train", "cuboid"), progress=False)
    terms = t._forward(t.model, t.stream.batch(0), 0)
    b = t.stream.batch(0)
    params = t.model(b["params"], b["mask"])[1]
    expected = losses.coverage(losses.pairwise(params, b["params"], t.handle_type, t.probes, "l2"),
                               t.model(b["params"], b["mask"])[2], b["mask"])
    assert torch.allclose(terms["coverage"], expected)


def test_vae_logs_the_regulariser(data, tmp_path):
    out = run(preset("cuboid-vae", data=data, out=tmp_path / "v", **{**TINY, "iterations": 3}), progress=False)
    assert all("regulariser" in r and r["regulariser"] > 0 for r in rows(out))


def test_short_runs_are_bit_identical(data, tmp_path):
    cfg = dict(iterations=6)
    a = trainer(data, tmp_path / "a", "cuboid-vae", **cfg)
    a.fit()
    b = trainer(data, tmp_path / "b", "cuboid-vae", **cfg)
    b.fit()
    for (k, va), vb in zip(a.model.state_dict().items(), b.model.state_dict().values()):
        assert torch.equal(va, vb), k
    strip = lambda rs: [{k: v for k, v in r.items() if k != "time_s"} for r in rs]  # noqa: E731
    assert strip(rows(tmp_path / "a")) == strip(rows(tmp_path / "b"))


def test_data_order_is_a_pure_function_of_seed_and_step(data):
    ds = open_dataset(data, "train", "cuboid")
    s1, s2 = ShapeStream(ds, 3, seed=5, num_points=64), ShapeStream(ds, 3, seed=5, num_points=64)
    for step in (7, 0, 3):  # any order of asking
        b1, b2 = s1.batch(step), s2.batch(step)
        assert b1["ids"] == b2["ids"] and torch.equal(b1["points"], b2["points"])
    # each epoch visits every shape once
    stream = [i for step in range(4) for i in s1.indices(step)]  # 12 = 3 epochs of 4
    for ep in range(3):
        assert sorted(stream[4 * ep : 4 * ep + 4]) == [0, 1, 2, 3]
    other = ShapeStream(ds, 3, seed=6, num_points=64)
    assert [s1.indices(k) for k in range(4)] != [other.indices(k) for k in range(4)]  # the seed matters


def test_distributed_shards_are_disjoint_and_cover_the_epoch(data):
    ds = open_dataset(data, "train", "cuboid")
    shards = [ShapeStream(ds, 2, seed=1, num_points=8, rank=r, world=2).indices(0) for r in range(2)]
    assert sorted(shards[0] + shards[1]) == [0, 1, 2, 3]


def test_presets_are_the_papers_settings():
    p = PRESETS
    assert set(p) == {"cuboid-parse", "spheremesh-parse", "cuboid-ae", "cuboid-vae", "spheremesh-vae", "ablation-joint",
                      "ablation-l2", "unsupervised-cuboid", "unsupervised-superquadric"}  # baselines: test_unsupervised_train.py
    assert (p["spheremesh-vae"].model.kind, p["spheremesh-vae"].model.handle_type) == ("vae", "sphere_triangle")
    assert (p["spheremesh-vae"].model.num_handles, p["spheremesh-vae"].model.latent_dim) == (50, 256)  # Fig. 1
    assert (p["cuboid-parse"].model.num_handles, p["spheremesh-parse"].model.num_handles) == (30, 50)
    assert p["spheremesh-parse"].model.handle_type == "sphere_triangle"
    assert [p[k].model.latent_dim for k in ("cuboid-parse", "cuboid-ae", "cuboid-vae")] == [1024, 512, 256]
    assert all(c.optim.lr == 1e-3 and c.optim.iterations == 5000 and c.loss.probes_per_axis == 4 for c in p.values())
    assert p["ablation-joint"].optim.schedule == "joint" and p["ablation-l2"].loss.similarity == "l2"
    assert p["cuboid-ae"].optim.schedule == "alternating" and p["cuboid-ae"].loss.similarity == "field"
    assert (p["cuboid-vae"].loss.vae_lambda, p["cuboid-vae"].loss.vae_c) == (0.1, 0.01)
    assert all(c.loss.backend == DEFAULT_BACKEND for c in p.values())


@pytest.mark.parametrize("bad", [{"batch_size": 1}, {"iterations": 0}, {"lr": 0.0}, {"handle_type": "blob"}])
def test_bad_config_values_are_one_clear_error(bad):
    with pytest.raises(ShapeHandlesError):
        PRESETS["cuboid-ae"].replace(**bad).validate()


def test_wrong_handle_type_for_the_dataset(data, tmp_path):
    with pytest.raises(ShapeHandlesError, match="holds cuboid handles"):
        run(preset("spheremesh-parse", data=data, out=tmp_path / "s", **TINY), progress=False)


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shapehandles.cli.main", *map(str, args)],
                          capture_output=True, text=True, env=ENV, timeout=300)


def test_train_command_writes_a_run_folder_and_takes_overrides(data, tmp_path):
    out = tmp_path / "run"
    p = cli("train", "cuboid-ae", "--data", data, "-o", out, "--iterations", "3", "--batch-size", "4",
            "--hidden", "32", "--latent-dim", "16", "--num-handles", "6", "--log-every", "1")
    assert p.returncode == 0, p.stderr
    cfg = json.loads((out / "config.json").read_text())
    got = (cfg["preset"], cfg["optim"]["iterations"], cfg["model"]["latent_dim"], cfg["model"]["kind"])
    assert got == ("cuboid-ae", 3, 16, "autoencoder")
    assert len(rows(out)) == 6 and (out / "loss_curve.png").exists()
    assert "it/s" in p.stderr or "s/it" in p.stderr  # the progress bar


@pytest.mark.parametrize("args,needle", [
    (["cuboid-ae", "-o", "{out}"], "--data"),
    (["cuboid-ae", "--data", "{data}", "-o", "{out}", "--resume"], "no checkpoint"),
])
def test_train_command_failures_are_one_line(data, tmp_path, args, needle):
    fill = {"out": tmp_path / "o", "data": data}
    p = cli("train", *[a.format(**fill) for a in args])
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr, p.stderr


def test_missing_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(ShapeHandlesError, match="not a prepared dataset"):
        run(preset("cuboid-ae", data=tmp_path / "nope", out=tmp_path / "o", **TINY), progress=False)


def test_spheremesh_parse_trains_on_sphere_triangles(tmp_path):
    tri = [[[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0]], [[0.2, 0.1, 0.05, 0, -0.5, 0, 0, 0.5, 0, 0.3, 0, 0]],
           [[0.1, 0.1, 0.1, 0, 0, -0.5, 0, 0, 0.5, 0, 0.5, 0], [0.1, 0.2, 0.1, 0.2, 0, 0, 0.6, 0, 0, 0.3, 0.3, 0.3]]]
    data = make_dataset(tmp_path / "d", shapes=tri, handle_type="sphere_triangle")
    out = run(preset("spheremesh-parse", data=data, out=tmp_path / "r", **{**TINY, "iterations": 3, "batch_size": 3}),
              progress=False)
    log = rows(out)
    assert len(log) == 6 and all(r["coverage"] > 0 for r in log)


def test_fused_backend_trains_like_the_default(data, tmp_path):
    """--backend fused swaps the loss implementation only: the first logged terms agree."""
    first = []
    for backend in ("auto", "fused"):
        out = run(preset("cuboid-ae", data=data, out=tmp_path / backend, backend=backend,
                         **{**TINY, "iterations": 3, "log_every": 1}), progress=False)
        first.append(rows(out)[0])
    for key in ("coverage", "precision", "loss"):
        assert abs(first[0][key] - first[1][key]) <= 1e-4 * max(1.0, abs(first[0][key])), (key, first)


def test_warns_when_training_switches_off_every_handle(data, tmp_path, capsys):
    """The joint ablation's collapse (all existence -> 0 makes P = C = 0) gets one warning line."""
    t = trainer(data, tmp_path / "w", iterations=2)
    t.fit()
    assert "warning" not in capsys.readouterr().err
    last = t.model.decoder.existence_branch[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(-20.0)
    t.finish()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "switches off every handle" in err, err
