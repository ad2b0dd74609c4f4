"""Every CLI command fed malformed input: non-zero exit, one clear line naming the problem on
stderr, no traceback, and nothing (half-)written at the output path.

The commands run in-process through ``shapehandles.cli.main.main`` (one torch import for the
whole module); ``test_subprocess_spot_checks`` runs a few of them as real processes too.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _train_fixtures import TINY, make_dataset
from conftest import assert_clean_failure, run_cli

from shapehandles.cli.main import main as cli_main
from shapehandles.handle_file import HandleSet, save_handles

BOX = [0, 0, 0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Good and bad inputs, and two tiny checkpoints (a parser and a VAE), made once."""
    from shapehandles.train import preset, run

    d = tmp_path_factory.mktemp("bad")
    f: dict[str, Path] = {}
    f["good"] = save_handles(HandleSet("cuboid", np.array([BOX, [0.4, 0.3, 0, 0.1, 0.2, 0.1, 1, 1, 0, 0, 0, 1]])), d / "good.json")
    f["none_exist"] = save_handles(HandleSet("cuboid", np.array([BOX]), np.array([0.1])), d / "none_exist.json")
    f["empty"] = d / "empty.json"
    f["empty"].write_text("")
    for name, obj in {
        "wrong_type": {"format": "shapehandles/1", "type": "superblob", "params": [BOX]},
        "wrong_length": {"format": "shapehandles/1", "type": "cuboid", "params": [BOX[:9]]},
        "negative_size": {"format": "shapehandles/1", "type": "cuboid", "params": [BOX[:3] + [0.1, -0.2, 0.1] + BOX[6:]]},
        "sphere_negative_radius": {"format": "shapehandles/1", "type": "sphere_triangle", "params": [[-1] + [0] * 11]},
    }.items():
        f[name] = d / f"{name}.json"
        f[name].write_text(json.dumps(obj))
    f["nan"] = d / "nan.json"
    f["nan"].write_text('{"format": "shapehandles/1", "type": "cuboid", "params": [[NaN,0,0,1,1,1,1,0,0,0,1,0]]}')
    f["random_obj"] = d / "random.obj"
    f["random_obj"].write_bytes(np.random.default_rng(0).bytes(4096))
    f["random_ply"] = d / "random.ply"
    f["random_ply"].write_bytes(b"ply\n" + np.random.default_rng(1).bytes(2048))
    f["empty_off"] = d / "empty.off"
    f["empty_off"].write_text("")
    f["nan_obj"] = d / "nan.obj"
    f["nan_obj"].write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    f["past_off"] = d / "past.off"
    f["past_off"].write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    f["no_faces_off"] = d / "nofaces.off"
    f["no_faces_off"].write_text("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
    f["three_points"] = d / "three.npy"
    np.save(f["three_points"], np.eye(3, dtype=np.float32))
    f["seg_short"] = d / "short.seg"
    f["seg_short"].write_text("0\n1\n")
    f["tetra_off"] = d / "tetra.off"
    f["tetra_off"].write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")

    data = make_dataset(d / "data")
    tiny = {**TINY, "iterations": 3, "checkpoint_every": 3}
    f["parser_ckpt"] = run(preset("cuboid-parse", data=data, out=d / "parser", **tiny), progress=False) / "checkpoint.safetensors"
    f["vae_ckpt"] = run(preset("cuboid-vae", data=data, out=d / "vae", **tiny), progress=False) / "checkpoint.safetensors"
    f["truncated_ckpt"] = d / "truncated.safetensors"
    raw = f["vae_ckpt"].read_bytes()
    f["truncated_ckpt"].write_bytes(raw[: len(raw) // 2])
    f["data"] = data
    return f


def run_inproc(capsys, *argv) -> tuple[int, str]:
    """Run ``shapehandles ARGV`` in this process; return (exit code, stderr)."""
    with pytest.raises(SystemExit) as e:
        cli_main([str(a) for a in argv])
    return e.value.code, capsys.readouterr().err


# (name, argv with {placeholders}, words that the one stderr line must contain, output that must not exist)
CASES = [
    ("info: missing file", ["info", "{d}/missing.json"], ["not found", "missing.json"], None),
    ("info: empty file", ["info", "{empty}"], ["empty"], None),
    ("info: wrong handle type", ["info", "{wrong_type}"], ["unknown handle type", "superblob"], None),
    ("info: wrong length", ["info", "{wrong_length}"], ["9 parameters"], None),
    ("info: negative size", ["info", "{negative_size}"], ["negative size"], None),
    ("info: NaN", ["info", "{nan}"], ["nan"], None),
    ("export: negative radius", ["export", "{sphere_negative_radius}", "-o", "{d}/x1.glb"], ["negative radius"], "x1.glb"),
    ("export: unknown format", ["export", "{good}", "-o", "{d}/x2.stl"], ["x2.stl"], "x2.stl"),
    ("export: output under a file (unwritable)", ["export", "{good}", "-o", "{good}/x3.glb"], ["x3.glb"], None),
    ("render: random bytes .obj", ["render", "{good}", "{random_obj}", "-o", "{d}/r1.png"], ["random.obj"], "r1.png"),
    ("render: NaN handle file", ["render", "{nan}", "-o", "{d}/r2.png"], ["nan"], "r2.png"),
    ("render: no existing handle", ["render", "{none_exist}", "-o", "{d}/r3.png"], ["no existing handle"], "r3.png"),
    ("export: output is the input", ["export", "{good}", "-o", "{good}"], [".glb", "good.json"], None),
    ("fit-cuboids: mesh with NaN vertices", ["fit-cuboids", "{nan_obj}", "--segmentation", "{seg_short}", "-o", "{d}/f1.json"], ["nan"], "f1.json"),
    ("fit-cuboids: segmentation of the wrong length", ["fit-cuboids", "{tetra_off}", "--segmentation", "{seg_short}", "-o", "{d}/f2.json"], ["short.seg"], "f2.json"),
    ("fit-cuboids: faces past the vertex list", ["fit-cuboids", "{past_off}", "--segmentation", "{seg_short}", "-o", "{d}/f3.json"], ["past.off"], "f3.json"),
    ("spheremesh: empty mesh file", ["spheremesh", "{empty_off}", "-o", "{d}/s1.json"], ["empty.off"], "s1.json"),
    ("spheremesh: mesh without faces", ["spheremesh", "{no_faces_off}", "-o", "{d}/s2.json"], ["nofaces.off"], "s2.json"),
    ("spheremesh: random bytes .ply", ["spheremesh", "{random_ply}", "-o", "{d}/s3.json"], ["random.ply"], "s3.json"),
    ("parse: point cloud with 3 points", ["parse", "{three_points}", "--checkpoint", "{parser_ckpt}", "-o", "{d}/p1.json"], ["3"], "p1.json"),
    ("parse: truncated checkpoint", ["parse", "{tetra_off}", "--checkpoint", "{truncated_ckpt}", "-o", "{d}/p2.json"], ["truncated.safetensors"], "p2.json"),
    ("parse: checkpoint of another preset", ["parse", "{tetra_off}", "--checkpoint", "{vae_ckpt}", "-o", "{d}/p3.json"], ["vae"], "p3.json"),
    ("parse: missing mesh", ["parse", "{d}/nope.obj", "--checkpoint", "{parser_ckpt}", "-o", "{d}/p4.json"], ["nope.obj"], "p4.json"),
    ("parse: output onto its mesh", ["parse", "{tetra_off}", "--checkpoint", "{parser_ckpt}", "-o", "{tetra_off}"], [".json", "tetra.off"], None),
    ("sample: parser checkpoint", ["sample", "--checkpoint", "{parser_ckpt}", "-n", "2", "-o", "{d}/samples1"], ["parser"], "samples1"),
    ("sample: truncated checkpoint", ["sample", "--checkpoint", "{truncated_ckpt}", "-n", "2", "-o", "{d}/samples2"], ["truncated.safetensors"], "samples2"),
    ("complete: negative size", ["complete", "--checkpoint", "{vae_ckpt}", "{negative_size}", "-o", "{d}/c1"], ["negative size"], "c1"),
    ("edit: wrong handle type", ["edit", "--checkpoint", "{vae_ckpt}", "{good}", "{sphere_negative_radius}", "-o", "{d}/e1"], ["negative radius"], "e1"),
    ("interpolate: empty handle file", ["interpolate", "--checkpoint", "{vae_ckpt}", "{empty}", "{good}", "-o", "{d}/i1"], ["empty"], "i1"),
    ("iou: random bytes as ground truth", ["iou", "{good}", "{random_obj}"], ["random.obj"], None),
    ("evaluate: missing prediction folder", ["evaluate", "--pred", "{d}/nopred", "--gt", "{good}"], ["nopred"], None),
    ("evaluate: report that is not .json", ["evaluate", "--pred", "{good}", "--gt", "{good}", "--out", "{d}/rep.md"], [".json", "rep.md"], "rep.md"),
    ("train: missing data folder", ["train", "--no-progress", "cuboid-ae", "--data", "{d}/nodata", "-o", "{d}/t1"], ["nodata"], "t1"),
    ("train: a folder that holds a run", ["train", "--no-progress", "cuboid-ae", "--data", "{data}", "-o", "{d}/parser"], ["--overwrite"], None),
    ("train: resume without a checkpoint", ["train", "--no-progress", "--resume", "cuboid-ae", "--data", "{data}", "-o", "{d}/t2"], ["checkpoint"], "t2/checkpoint.safetensors"),
    ("prepare: missing root", ["prepare", "folder", "--root", "{d}/nomeshes", "-o", "{d}/prep1", "--quiet"], ["nomeshes"], "prep1/manifest.json"),
    ("editor: missing handle file", ["editor", "{d}/missing.json"], ["missing.json"], None),
    ("demo: output inside a file", ["demo", "--quick", "-o", "{good}/demo"], ["demo"], None),
    ("gallery: NaN handle file", ["gallery", "{good}", "{nan}", "-o", "{d}/g1.png"], ["nan"], "g1.png"),
    ("orient: mesh without faces", ["orient", "{no_faces_off}", "-o", "{d}/o1.obj"], ["nofaces.off"], "o1.obj"),
    ("orient: mesh with NaN vertices", ["orient", "{nan_obj}", "-o", "{d}/o2.obj"], ["nan"], "o2.obj"),
    ("fit: mesh without faces", ["fit", "{no_faces_off}", "-o", "{d}/f1.json", "--quiet"], ["nofaces.off"], "f1.json"),
    ("fit: mesh with NaN vertices", ["fit", "{nan_obj}", "-o", "{d}/f2.json", "--quiet"], ["nan"], "f2.json"),
    ("evaluate-samples: parser checkpoint", ["evaluate-samples", "--checkpoint", "{parser_ckpt}", "--reference", "{data}", "-o", "{d}/es1"], ["parser"], "es1"),
    ("evaluate-samples: not a prepared dataset", ["evaluate-samples", "--checkpoint", "{vae_ckpt}", "--reference", "{d}", "-o", "{d}/es2"], ["not a prepared dataset"], "es2"),
]


# Commands whose only bad input is not an argument, tested where that input is set up.
ELSEWHERE = {"models": "test_pretrained.py::test_models_with_a_missing_models_folder_is_one_line ($SHAPEHANDLES_MODELS)"}


@pytest.mark.parametrize("name,argv,needles,output", CASES, ids=[c[0] for c in CASES])
def test_bad_input(files, capsys, name, argv, needles, output):
    d = files["good"].parent
    subst = {k: str(v) for k, v in files.items()} | {"d": str(d)}
    args = [a.format(**subst) for a in argv]
    code, err = run_inproc(capsys, *args)
    assert code not in (0, None), err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("shapehandles: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n.format(**subst).lower() in lines[0].lower(), (n, lines[0])
    if output is not None:
        assert not (d / output).exists(), f"{output} was written"
    assert not [p for p in d.iterdir() if p.name.startswith(".") and ".tmp" in p.name], "a temporary file was left"


def test_at_least_25_cases_cover_every_command():
    from shapehandles.cli.main import available_commands

    assert len(CASES) >= 25
    covered = {argv[0] for _, argv, _, _ in CASES}
    covered |= ELSEWHERE.keys()
    missing = set(available_commands()) - covered
    assert not missing, f"no bad-input case for {sorted(missing)}"


def test_subprocess_spot_checks(files, tmp_path):
    """The same contract holds for real processes (exit code 2, one line, no traceback)."""
    proc = run_cli("info", files["nan"])
    assert_clean_failure(proc, "nan")
    assert proc.returncode == 2
    proc = run_cli("parse", files["three_points"], "--checkpoint", files["truncated_ckpt"], "-o", tmp_path / "x.json")
    assert_clean_failure(proc)
    assert not (tmp_path / "x.json").exists()
