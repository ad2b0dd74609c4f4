"""``shapehandles evaluate-samples``: the JSON line and the report on a tiny procedural dataset, a
VAE whose samples have no surface, and bad inputs (one line, exit 2, nothing written)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _train_fixtures import SHAPES, TINY, make_dataset, train_tiny_vae
from conftest import assert_clean_failure, run_cli

from shapehandles.cli.main import main as cli_main
from shapehandles.handle_file import load_handles, save_handles

KEYS = {"mmd_cd", "cov_cd", "nna_cd", "n_samples", "n_reference", "empty_samples", "points", "seed", "split",
        "prior", "spectrum", "seconds"}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A procedural dataset (real ``prepare``), a tiny VAE, parser and auto-encoder trained on it,
    a sphere-mesh dataset, a dataset whose test split holds one shape and one with a shape
    without handles."""
    from shapehandles.threads import torch_threads
    from shapehandles.train import preset, run

    d = tmp_path_factory.mktemp("evs")
    proc = run_cli("prepare", "procedural", "--count", "24", "--points", "128", "-o", d / "data", "--quiet")
    assert proc.returncode == 0, proc.stderr
    f = {"d": d, "data": d / "data", "vae": train_tiny_vae(d / "data", d / "vae", iterations=3)}
    tiny = {**TINY, "iterations": 2, "checkpoint_every": 2}
    with torch_threads():
        for name, kind in (("parser", "cuboid-parse"), ("ae", "cuboid-ae")):
            f[name] = run(preset(kind, data=d / "data", out=d / name, **tiny), progress=False) / "checkpoint.safetensors"
    spheres = [[[0.1, 0.1, 0.1, 0, 0, 0, 0.5, 0, 0, 0, 0.5, 0]], [[0.2, 0.1, 0.1, 0, 0, 0, 0, 0.5, 0, 0.5, 0, 0]]]
    f["spheres"] = make_dataset(d / "spheres", shapes=spheres, handle_type="sphere_triangle", split="test")
    f["one_test"] = make_dataset(d / "one_test", shapes=SHAPES)
    first = f["one_test"] / "shapes" / "toy00.json"
    hs = load_handles(first)
    hs.meta["split"] = "test"
    save_handles(hs, first)
    f["bare"] = make_dataset(d / "bare", shapes=SHAPES)
    bare = f["bare"] / "shapes" / "toy01.json"
    hs = load_handles(bare)
    hs.existence[:] = 0.0
    save_handles(hs, bare)
    (d / "not_data").mkdir()
    return f


def test_json_line_and_report(files, tmp_path):
    out = tmp_path / "report"
    proc = run_cli("evaluate-samples", "--checkpoint", files["vae"], "--reference", files["data"],
                   "-n", "5", "--points", "64", "--seed", "3", "-o", out)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout
    m = json.loads(lines[0])
    assert set(m) == KEYS
    n_test = sum(json.loads(p.read_text())["meta"]["split"] == "test" for p in (files["data"] / "shapes").glob("*.json"))
    n_train = sum(json.loads(p.read_text())["meta"]["split"] == "train" for p in (files["data"] / "shapes").glob("*.json"))
    assert (m["n_samples"], m["n_reference"], m["points"], m["seed"], m["split"]) == (5, n_test, 64, 3, "test")
    assert 0.0 <= m["nna_cd"] <= 1.0 and 0.0 < m["cov_cd"] <= 1.0 and m["mmd_cd"] > 0
    assert m["spectrum"]["train_codes"] == n_train
    assert 0 < m["spectrum"]["codes"]["effective_rank"] <= TINY["latent_dim"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.md", "samples.png", "spectrum.png"]
    saved = json.loads((out / "metrics.json").read_text())
    assert {k: saved[k] for k in m} == m and saved["checkpoint"] == str(files["vae"])
    assert "1-NNA-CD" in (out / "report.md").read_text()


def test_default_n_is_the_reference_count_and_the_seed_repeats(files, capsys):
    lines = []
    for _ in range(2):
        cli_main(["evaluate-samples", "--checkpoint", str(files["vae"]), "--reference", str(files["data"]),
                  "--points", "32", "--split", "train"])
        lines.append(json.loads(capsys.readouterr().out))
    a, b = ({k: v for k, v in m.items() if k != "seconds"} for m in lines)
    assert a == b
    assert a["n_samples"] == a["n_reference"] == a["spectrum"]["train_codes"]


def test_samples_without_surface_count_as_the_worst(files):
    """A real VAE whose existence branch is switched off: every sample is empty, so no reference is
    covered, MMD is undefined (null) and 1-NNA tells every cloud apart."""
    import torch

    from shapehandles.apps.outputs import load_model
    from shapehandles.eval.sample_report import evaluate

    model = load_model(files["vae"], "test")
    last = model.model.decoder.existence_branch[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(-50.0)
    m = evaluate(model, files["data"], 4, "test", 32, 0).metrics
    assert (m["empty_samples"], m["mmd_cd"], m["cov_cd"], m["nna_cd"]) == (4, None, 0.0, 1.0)


CASES = [
    ("parser checkpoint", ["--checkpoint", "{parser}"], ["parser"]),
    ("auto-encoder checkpoint", ["--checkpoint", "{ae}"], ["no prior"]),
    ("missing checkpoint", ["--checkpoint", "{d}/nope.safetensors"], ["nope.safetensors"]),
    ("not a prepared dataset", ["--reference", "{d}/not_data"], ["not a prepared dataset"]),
    ("missing dataset", ["--reference", "{d}/nowhere"], ["nowhere"]),
    ("dataset of another handle type", ["--reference", "{spheres}"], ["sphere_triangle", "cuboid"]),
    ("split with one shape", ["--reference", "{one_test}"], ["at least 2"]),
    ("reference without a surface", ["--reference", "{bare}", "--split", "train"], ["toy01", "no surface"]),
    ("unknown split", ["--split", "holdout"], ["holdout"]),
    ("-n 0", ["-n", "0"], ["-n"]),
    ("--points 0", ["--points", "0"], ["--points"]),
    ("output onto the dataset", ["-o", "{data}"], ["input"]),
]


@pytest.mark.parametrize("name,argv,needles", CASES, ids=[c[0] for c in CASES])
def test_bad_input(files, capsys, tmp_path, name, argv, needles):
    subst = {k: str(v) for k, v in files.items()}
    given = dict(zip(argv[::2], argv[1::2]))
    args = {"--checkpoint": "{vae}", "--reference": "{data}", "--points": "16", "-o": str(tmp_path / "out")} | given
    flat = ["evaluate-samples"] + [x.format(**subst) for kv in args.items() for x in kv]
    with pytest.raises(SystemExit) as e:
        cli_main(flat)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("shapehandles: error: "), err
    for needle in needles:
        assert needle.lower() in err.lower(), err
    assert not (tmp_path / "out").exists()


def test_bad_input_as_a_real_process(files, tmp_path):
    proc = run_cli("evaluate-samples", "--checkpoint", files["ae"], "--reference", files["data"], "-o", tmp_path / "o")
    assert_clean_failure(proc, "no prior")
    assert proc.returncode == 2 and proc.stdout == "" and not (tmp_path / "o").exists()
