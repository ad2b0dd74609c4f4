"""benchmarks/exp_table1_baselines.py: every method on the same held-out meshes, one section per
category that a rerun replaces, the summary above them, and bad arguments refused in one line."""

from __future__ import annotations

import functools
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_fixtures import TINY, make_dataset
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st

from shapehandles.eval import evaluator
from shapehandles.eval.protocol import PROTOCOL
from shapehandles.handle_file import Frame, HandleSet, save_handles
from shapehandles.train import preset, run

sys.path.insert(0, str(REPO / "benchmarks"))
import exp_table1_baselines as bl  # noqa: E402

torch.set_num_threads(1)

# (centre, half-extents) closed boxes per mesh: a stool (seat on a post) and a block
MESHES = {"stool": [((0, 0.3, 0), (0.5, 0.08, 0.5)), ((0, -0.3, 0), (0.1, 0.5, 0.1))],
          "block": [((0, 0, 0), (0.6, 0.3, 0.2))]}
CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
QUADS = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]  # outward


def write_obj(path: Path, boxes) -> None:
    lines, faces = [], []
    for k, (c, h) in enumerate(boxes):
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(c) + CORNERS * np.asarray(h)]
        faces += [f"f {8 * k + a + 1} {8 * k + b + 1} {8 * k + d + 1}" for q in QUADS for a, b, d in
                  ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    path.write_text("\n".join(lines + faces) + "\n")


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> dict[str, Path]:
    """A prepared folder of two held-out chairs naming their meshes, and a tiny supervised and unsupervised parser."""
    root = tmp_path_factory.mktemp("bl")
    for stem, boxes in MESHES.items():
        write_obj(root / f"{stem}.obj", boxes)
        hs = HandleSet("cuboid", np.array([[*c, *h, 1, 0, 0, 0, 1, 0] for c, h in boxes], float), frame=Frame(),
                       meta={"category": "chair", "split": "test", "source_path": str(root / f"{stem}.obj")})
        save_handles(hs, root / "data" / "shapes" / f"{stem}.json")
    toy = make_dataset(root / "toy")
    for name in ("cuboid-parse", "unsupervised-cuboid"):
        run(preset(name, data=toy, out=root / name, **{**TINY, "iterations": 2}), progress=False)
    return {"root": root, "data": root / "data", "sup": root / "cuboid-parse", "unsup": root / "unsupervised-cuboid"}


@pytest.fixture
def small_protocol(monkeypatch) -> None:
    """Fewer IoU and surface points: the harness is under test here, not the protocol (test_eval_*), and
    100k-point nearest neighbours to a poor tiny parser's surface take seconds each."""
    small = replace(PROTOCOL, n_volume=20_000, n_surface=4_000)
    monkeypatch.setattr(evaluator, "evaluate_pair", functools.partial(evaluator.evaluate_pair, protocol=small))


def sections(text: str) -> list[str]:
    return re.findall(r"^## (\w+)$", text, re.M)


def test_every_method_on_every_mesh_and_a_rerun_replaces_its_section(setup, small_protocol, tmp_path, capsys):
    out, base = tmp_path / "t.md", ["--data", str(setup["data"]), "--work", str(tmp_path / "w"), "--out", str(tmp_path / "t.md")]
    bl.main(["--category", "chair", *base, "--refine", "--max-handles", "2",
             "--method", f"supervised cuboid=checkpoint:{setup['sup']}",
             "--method", f"unsupervised cuboid=checkpoint:{setup['unsup']}", "--method", "fit cuboid=fit:cuboid"])
    text = out.read_text()
    labels = ["supervised cuboid", "supervised cuboid + refine", "unsupervised cuboid", "unsupervised cuboid + refine",
              "fit cuboid"]
    table = {m.group(1): [float(v) for v in m.group(2, 3, 4, 5, 6, 7)]
             for m in re.finditer(r"^\| ([^|]+?) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|",
                                  text, re.M)}
    assert set(labels) <= set(table)
    for label in labels:
        iou, voxel, chamfer, fscore, handles, seconds = table[label]
        # seconds are printed to 0.01 s: a tiny parser's 5 ms reads as 0.00, the fit's seconds as more
        assert 0 <= iou <= 1 and 0 <= voxel <= 1 and 0 <= fscore <= 1 and chamfer > 0 and seconds >= 0
        assert 1 <= handles <= (2 if label == "fit cuboid" else TINY["num_handles"])
    assert table["fit cuboid"][5] > 0
    assert table["fit cuboid"][0] > 0.5  # two boxes fit boxes well
    assert "0.311 (the paper)" in text and "0.129 (Tulsiani 2017)" in text
    assert "supervised cuboid / unsupervised cuboid:" in text and "2.41x" in text
    assert len(list((tmp_path / "w" / "fit_cuboid").glob("*.json"))) == 2
    printed = capsys.readouterr().out
    lines = [re.split(r"\s{2,}", line.strip())[:2] for line in printed.splitlines() if re.match(r"\s*\w+  .* IoU \d", line)]
    assert sorted(map(tuple, lines)) == sorted((stem, label) for stem in MESHES for label in labels)

    bl.main(["--category", "table", *base, "--limit", "1", "--method", f"one=checkpoint:{setup['unsup']}"])
    bl.main(["--category", "chair", *base, "--limit", "1", "--method", f"one=checkpoint:{setup['sup']}"])
    text = out.read_text()
    assert sections(text) == ["chair", "table"] and text.count("## Summary") == 1
    chair = text[text.index("## chair"): text.index("## table")]
    assert "| one |" in chair and "| supervised cuboid" not in chair and "1 held-out meshes" in chair
    assert re.search(r"^\| held-out meshes \| 1 \| 1 \|$", text, re.M)
    assert "| supervised cuboid" not in text  # the summary was rebuilt from the sections


@pytest.mark.parametrize("args, needle", [
    (["--method", "x=magic:thing"], "unknown kind 'magic'"),
    (["--method", "no kind here"], "expected LABEL=KIND:WHAT"),
    (["--method", "u=checkpoint:/nonexistent/run"], "checkpoint not found"),
    (["--method", "m=model:no-such-model"], "no shipped model"),
    (["--method", "f=fit:sphere"], "the fit takes"),
    (["--method", "f=fit:cuboid", "--split", "val"], "no val records with a mesh"),
])
def test_bad_arguments_are_one_clear_line(setup, tmp_path, args, needle):
    with pytest.raises(SystemExit) as e:
        bl.main(["--category", "chair", "--data", str(setup["data"]), "--out", str(tmp_path / "t.md"), *args])
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "t.md").exists()


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from(bl.CATEGORIES), min_size=1, max_size=8))
def test_results_file_holds_each_category_once_in_order(tmp_path_factory, order):
    out = tmp_path_factory.mktemp("s") / "t.md"
    meta = {"n": 3, "split": "test", "up": "record", "machine": "m", "load": (1.0, 1.0), "data": "`d`", "categories": "c"}
    for k, cat in enumerate(order):
        row = bl.Row(f"fit {k}", "cuboid", "fit", False, dict.fromkeys(bl.METRICS, 0.5))
        bl.write_section(out, cat, bl.section(cat, "cmd", meta, [row]))
    text = out.read_text()
    assert sections(text) == [c for c in bl.CATEGORIES if c in order]
    last = {cat: k for k, cat in enumerate(order)}
    assert set(re.findall(r"^\| (fit \d+) \|", text, re.M)) == {f"fit {k}" for k in last.values()}


def test_a_mesh_without_an_inside_is_left_out_and_named(setup, small_protocol, tmp_path):
    """An open sheet has no IoU under protocol v1: the run scores the other meshes and names it."""
    data = tmp_path / "data"
    sheet = tmp_path / "sheet.obj"
    sheet.write_text("v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nf 1 2 3\nf 1 3 4\n")
    for src in (setup["data"] / "shapes").glob("*.json"):
        (data / "shapes").mkdir(parents=True, exist_ok=True)
        (data / "shapes" / src.name).write_text(src.read_text())
    hs = HandleSet("cuboid", np.array([[0, 0, 0, 0.5, 0.1, 0.5, 1, 0, 0, 0, 1, 0]], float), frame=Frame(),
                   meta={"category": "chair", "split": "test", "source_path": str(sheet)})
    save_handles(hs, data / "shapes" / "sheet.json")
    out = tmp_path / "t.md"
    bl.main(["--category", "chair", "--data", str(data), "--work", str(tmp_path / "w"), "--out", str(out),
             "--max-handles", "2", "--method", "fit cuboid=fit:cuboid"])
    text = out.read_text()
    assert "2 held-out meshes" in text and "Left out, because protocol v1 cannot score a mesh without an inside: sheet." in text
