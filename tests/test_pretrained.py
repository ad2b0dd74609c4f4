"""Shipped models: ``scripts/ship_model.py``, ``shapehandles models``, ``parse --category / --handles``.

Two tiny parsers (cuboids, sphere-triangles) are trained by the real loop and shipped by the real
script into a temporary models folder (``$SHAPEHANDLES_MODELS``); every model that really ships in
the package is checked the same way, so a model added to ``src/shapehandles/pretrained/`` is
covered without touching this file.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from _train_fixtures import TINY, make_dataset
from conftest import REPO, assert_clean_failure

from shapehandles.data.procedural import generate
from shapehandles.pretrained import ENV, read_card, shipped

PACKAGE = REPO / "src" / "shapehandles" / "pretrained"
SCRIPT = REPO / "scripts" / "ship_model.py"
TRIANGLES = [  # sphere-triangle toy shapes (r1 r2 r3, c1, c2, c3)
    [[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0], [0.05, 0.05, 0.05, 0, -0.5, 0, 0, -0.2, 0.3, 0, -0.2, -0.3]],
    [[0.2, 0.1, 0.1, 0, 0, 0, 0.6, 0.1, 0, 0.3, 0.4, 0]],
]


def run(*args, models: Path | None = None, script: bool = False) -> subprocess.CompletedProcess:
    """``shapehandles ARGS`` (or the ship script) as a real process, with ``$SHAPEHANDLES_MODELS`` = ``models``."""
    env = {k: v for k, v in os.environ.items() if k != ENV}
    env.update({"PYTHONWARNINGS": "ignore", **({ENV: str(models)} if models else {})})
    cmd = [sys.executable, str(SCRIPT)] if script else [sys.executable, "-m", "shapehandles.cli.main"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, env=env, timeout=300)


def inproc(capsys, monkeypatch, models: Path, *argv, script: bool = False) -> tuple[int, str, str]:
    """The CLI (or the ship script) in this process: (exit code, stdout, stderr)."""
    import runpy

    from shapehandles.cli.main import main as cli_main

    monkeypatch.setenv(ENV, str(models))
    main = runpy.run_path(str(SCRIPT))["main"] if script else cli_main
    try:
        main([str(a) for a in argv])
        code = 0
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def write_off(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = ["OFF", f"{len(v)} {len(f)} 0", *(" ".join(map(str, x)) for x in v), *(f"3 {a} {b} {c}" for a, b, c in f)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> dict[str, Path]:
    """Runs of two tiny parsers, shipped by the script into ``models/``; a VAE; a procedural chair."""
    from shapehandles.pretrained.ship import ship
    from shapehandles.threads import torch_threads
    from shapehandles.train import preset
    from shapehandles.train import run as train

    d = tmp_path_factory.mktemp("pretrained")
    tiny = {**TINY, "iterations": 3, "checkpoint_every": 3}
    cuboids = make_dataset(d / "cuboids")
    spheres = make_dataset(d / "spheres", shapes=TRIANGLES, handle_type="sphere_triangle")
    with torch_threads():
        runs = {"cuboid": train(preset("cuboid-parse", data=cuboids, out=d / "run_cuboid", **tiny), progress=False),
                "sphere": train(preset("spheremesh-parse", data=spheres, out=d / "run_sphere", **tiny), progress=False),
                "vae": train(preset("cuboid-vae", data=cuboids, out=d / "run_vae", **tiny), progress=False)}
    models = d / "models"
    models.mkdir()
    notes = d / "notes.md"
    notes.write_text("Trained for three iterations: a test model.\n")
    proc = run(runs["cuboid"], "--name", "toy-chair-cuboid", "--category", "chair", "--card-notes", notes, models=models,
               script=True)  # the script as a real process once; the library call it makes for the other
    assert proc.returncode == 0, proc.stderr
    ship(runs["sphere"], "toy-animal-spheres", "animal", root=models)
    s = generate("chair", 7)
    return {**runs, "models": models, "chair": write_off(d / "chair.off", s.vertices, s.faces), "d": d}


def every_model() -> list[tuple[str, str]]:
    """(where, name) of each model the package ships, and of the two the fixture ships."""
    real = [("package", m.name) for m in shipped(PACKAGE)]
    return real + [("toy", "toy-chair-cuboid"), ("toy", "toy-animal-spheres")]


@pytest.mark.parametrize("where,name", every_model(), ids=lambda x: x)
def test_every_shipped_model_matches_its_card_and_parses_a_procedural_chair(toy, where, name, tmp_path):
    from safetensors import safe_open

    from shapehandles.handle_file import load_handles
    from shapehandles.inference import load_checkpoint

    root = PACKAGE if where == "package" else toy["models"]
    model = next(m for m in shipped(root) if m.name == name)
    with safe_open(str(model.weights), framework="pt") as f:
        keys = list(f.keys())
    assert keys and all(k.startswith("model/") for k in keys)  # inference only: no optimizer or RNG state
    loaded = load_checkpoint(model.weights)
    c, card = loaded.config, model.card
    assert (c.kind, c.handle_type, c.num_handles, c.num_points, c.latent_dim) == (
        "parser", card["handle_type"], card["num_handles"], card["num_points"], card["latent_dim"])
    out = tmp_path / "parsed.json"
    proc = run("parse", toy["chair"], "--category", card["category"], "--handles", card["handles"], "-o", out,
               models=None if where == "package" else root)
    assert proc.returncode == 0, proc.stderr
    hs = load_handles(out)
    assert (hs.type, len(hs), hs.meta["model"]) == (card["handle_type"], card["num_handles"], name)
    assert np.isfinite(hs.params).all()


@pytest.mark.parametrize("name", [m.name for m in shipped(PACKAGE)])
def test_every_shipped_card_says_where_the_demo_finds_its_held_out_meshes(name):
    """A ``held_out`` field parses, or the card's command prepares a source the demo can list itself."""
    from shapehandles.apps.demo.shipped import card_held_out, card_source

    card = next(m for m in shipped(PACKAGE) if m.name == name).card
    entries = card_held_out(card)
    assert entries or card_source(card)[0] not in (None, "folder"), f"{name}: the demo cannot find its held-out meshes"


def test_ship_script_fills_the_card_from_the_checkpoint_and_halves_the_weights(toy):
    from shapehandles.inference import load_checkpoint

    card = read_card(toy["models"] / "toy-chair-cuboid" / "MODEL_CARD.md")
    assert card["category"] == "chair" and card["handles"] == "cuboid" and card["num_handles"] == TINY["num_handles"]
    assert card["num_points"] == TINY["num_points"] and card["split"] == "train" and card["iou"] is None
    assert card["command"].startswith("shapehandles train cuboid-parse --data ") and "--iterations 3" in card["command"]
    assert card["schedule"].startswith("alternating, 2 x 3 iterations")
    text = (toy["models"] / "toy-chair-cuboid" / "MODEL_CARD.md").read_text()
    assert "Trained for three iterations" in text
    sphere = read_card(toy["models"] / "toy-animal-spheres" / "MODEL_CARD.md")
    assert (sphere["handles"], sphere["handle_type"]) == ("sphere_mesh", "sphere_triangle")
    # fp16 storage: the parse moves by far less than the handles' size
    full, half = load_checkpoint(toy["cuboid"]), load_checkpoint(toy["models"] / "toy-chair-cuboid" / "weights.safetensors")
    pts = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    a, b = full.parse_points(pts), half.parse_points(pts)
    assert np.abs(a.params - b.params).max() < 1e-2 and np.abs(a.existence - b.existence).max() < 1e-2
    shipped_size = (toy["models"] / "toy-chair-cuboid" / "weights.safetensors").stat().st_size
    weights_size = sum(v.numel() * 4 for v in full.model.state_dict().values())
    assert shipped_size < 0.6 * weights_size


def test_models_lists_what_ships(toy, capsys, monkeypatch):
    table = run("models", models=toy["models"])
    assert table.returncode == 0, table.stderr
    assert "toy-chair-cuboid" in table.stdout and "toy-animal-spheres" in table.stdout and "not measured" in table.stdout
    code, out, _ = inproc(capsys, monkeypatch, toy["models"], "models", "--json")
    assert code == 0 and len(out.strip().splitlines()) == 1
    rows = {r["name"]: r for r in json.loads(out)}
    assert rows["toy-animal-spheres"]["num_handles"] == TINY["num_handles"]
    assert rows["toy-chair-cuboid"]["size_bytes"] == (toy["models"] / "toy-chair-cuboid" / "weights.safetensors").stat().st_size


@pytest.mark.parametrize("args,needles", [
    (["--category", "spaceship"], ["no shipped model for spaceship", "toy-chair-cuboid (chair, cuboid)"]),
    (["--category", "chair", "--handles", "sphere_mesh"], ["no shipped model for chair / sphere_mesh", "toy-animal-spheres"]),
    ([], ["several shipped models", "--category"]),
    (["--checkpoint", "{cuboid}", "--category", "chair"], ["not both"]),
    (["--checkpoint", "{cuboid}", "--handles", "sphere_mesh"], ["cuboid parser", "sphere_mesh"]),
])
def test_bad_category_and_handles_are_refused_cleanly(toy, tmp_path, capsys, monkeypatch, args, needles):
    out = tmp_path / "x.json"
    code, _, err = inproc(capsys, monkeypatch, toy["models"], "parse", toy["chair"], *[a.format(**toy) for a in args], "-o", out)
    assert_clean_failure(subprocess.CompletedProcess([], code, "", err), *needles)
    assert code == 2 and not out.exists()


def test_no_shipped_model_is_one_line_in_a_real_process(toy, tmp_path, capsys, monkeypatch):
    (tmp_path / "empty").mkdir()
    proc = run("parse", toy["chair"], "--category", "chair", "-o", tmp_path / "x.json", models=tmp_path / "empty")
    assert_clean_failure(proc, "no shipped model for chair", "shipped models: none")
    assert proc.returncode == 2 and not (tmp_path / "x.json").exists()
    code, _, err = inproc(capsys, monkeypatch, tmp_path / "empty", "parse", toy["chair"], "-o", tmp_path / "x.json")
    assert_clean_failure(subprocess.CompletedProcess([], code, "", err), "give --checkpoint", "shipped models: none")


def test_a_card_that_does_not_match_its_weights_is_refused(toy, tmp_path, capsys, monkeypatch):
    models = tmp_path / "models"
    shutil.copytree(toy["models"] / "toy-chair-cuboid", models / "lying")
    card = models / "lying" / "MODEL_CARD.md"
    card.write_text(card.read_text().replace(f"num_handles: {TINY['num_handles']}", "num_handles: 30"))
    code, _, err = inproc(capsys, monkeypatch, models, "parse", toy["chair"], "--category", "chair", "-o", tmp_path / "x.json")
    assert_clean_failure(subprocess.CompletedProcess([], code, "", err), "do not match its model card", "N = 8")


def test_ship_script_refuses_bad_sources_cleanly(toy, tmp_path, capsys, monkeypatch):
    from safetensors.torch import save_file

    from shapehandles.models import checkpoint as ckpt_file

    ck = ckpt_file.read(toy["cuboid"])
    unfinished = tmp_path / "unfinished.safetensors"
    save_file(ck.tensors, str(unfinished), metadata={**ck.meta, "state": json.dumps({"step": 1, "complete": False})})
    for args, needle in (([toy["vae"], "--name", "v", "--category", "chair"], "only parsers ship"),
                         ([unfinished, "--name", "u", "--category", "chair"], "has not finished"),
                         ([toy["cuboid"], "--name", "toy-chair-cuboid", "--category", "chair"], "--overwrite"),
                         ([toy["cuboid"], "--name", "second", "--category", "chair"], "already ships as toy-chair-cuboid"),
                         ([toy["cuboid"], "--name", "Bad Name", "--category", "chair"], "model name"),
                         ([tmp_path / "nothing", "--name", "n", "--category", "chair"], "checkpoint not found")):
        code, _, err = inproc(capsys, monkeypatch, toy["models"], *args, script=True)
        assert_clean_failure(subprocess.CompletedProcess([], code, "", err), needle)
        assert code == 2
    assert sorted(p.name for p in toy["models"].iterdir()) == ["toy-animal-spheres", "toy-chair-cuboid"]


def test_package_data_ships_every_model_file():
    patterns = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["shapehandles"]
    for rel in ("pretrained/any-name/weights.safetensors", "pretrained/any-name/MODEL_CARD.md"):
        assert any(fnmatch.fnmatch(rel, p) for p in patterns), rel
    for f in (f for card in PACKAGE.glob("*/MODEL_CARD.md") for f in card.parent.iterdir()):  # each model's files
        rel = f.relative_to(PACKAGE.parent).as_posix()
        assert any(fnmatch.fnmatch(rel, p) for p in patterns), f"{rel} is not in pyproject.toml's package-data"


def test_models_with_a_missing_models_folder_is_one_line(capsys, monkeypatch, tmp_path):
    """``models`` takes no input but ``$SHAPEHANDLES_MODELS``; a folder that is not there: one line, exit 2."""
    code, out, err = inproc(capsys, monkeypatch, tmp_path / "nowhere", "models")
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2 and out == "" and len(lines) == 1 and "nowhere" in lines[0] and "Traceback" not in err
