"""Table 1 on real meshes (#17): a parser's held-out parses, with and without ``--refine``, beside
its supervision's own score on the same meshes and the paper's reported numbers.

For every shape of ``--split`` (default ``test``; ``heldout`` is val and test, both never trained
on) in one or more prepared datasets whose records name their mesh (``meta.source_path``: ``prepare
coseg`` / ``psb`` / ``folder``), the mesh is parsed as ``shapehandles parse --up U`` does (10,000
surface samples, seed 0; ``--up record``, the default, turns it as its record was prepared, so the
parser sees the supervision's orientation; ``--up auto`` is what a user without that knowledge
gets; ``--front auto`` also turns each upright mesh's estimated front to the model's, as ``parse
--front auto`` does; ``--views N`` keeps the best of N turned / mirrored views, as ``parse --views N``
does), then refined as ``parse --refine`` does, and the parses and the dataset's own handle sets (the supervision) are scored against the
meshes by ``shapehandles evaluate`` (protocol v1: IoU, Chamfer-L1, F-score@0.02). The model is a
shipped one (``--model NAME``) or a checkpoint (``--checkpoint RUN``). Appends one section per run
to ``benchmarks/results/table1.md`` (a rerun of the same model and data replaces its section).

    .venv/bin/python benchmarks/exp_table1.py --data COSEG_DIR --model chair-cuboid [--up auto] [--views 16] [--work /tmp/table1]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from shapehandles import atomic
from shapehandles.eval.report import machine
from shapehandles.handle_file import load_handles, save_handles
from shapehandles.data.points import read_points
from shapehandles.inference import load_checkpoint
from shapehandles.up_axis import UP_CHOICES

RESULTS = Path(__file__).parent / "results" / "table1.md"
# The paper's Table 1 (as reported; PartNet / its own meshes and protocol, not ours).
PAPER = {("chair", "cuboid"): 0.311, ("chair", "sphere_triangle"): 0.298, ("airplane", "sphere_triangle"): 0.307,
         ("animal", "sphere_triangle"): 0.761}


SPLITS = {"test": ("test",), "val": ("val",), "heldout": ("val", "test"), "all": ("train", "val", "test")}


def held_out(data: Path, split: str) -> list[tuple[str, Path, Path]]:
    """``(stem, handle file, mesh)`` of the split's records that name an existing mesh; says on
    stderr how many name none (a record prepared before source paths were absolute names its mesh
    relative to the folder prepare ran in)."""
    out, missing = [], []
    for f in sorted((data / "shapes").glob("*.json")):
        meta = load_handles(f).meta
        if meta.get("split") not in SPLITS[split]:
            continue
        mesh = Path(meta.get("source_path", ""))
        (out if mesh.is_file() else missing).append((f.stem, f, mesh))
    if missing:
        print(f"{data}: {len(missing)} of {len(out) + len(missing)} {split} records name no mesh found from here"
              f" (e.g. {missing[0][2]}): left out", file=sys.stderr)
    return out


def pooled(data: list[Path], split: str) -> list[tuple[str, Path, Path]]:
    """:func:`held_out` over several datasets, or one clear line when none is left or two share a name."""
    shapes = [s for d in data for s in held_out(d, split)]
    if not shapes:
        raise SystemExit(f"{' '.join(map(str, data))}: no {split} records with a mesh (meta.source_path)")
    if len({stem for stem, _, _ in shapes}) < len(shapes):
        raise SystemExit("two datasets hold a record of the same name: pool datasets of distinct shapes")
    return shapes


def turned(points: np.ndarray, record: Path, up: str) -> np.ndarray:
    """The rotation ``Q`` that ``parse --up up`` turns ``points`` by; for ``up == "record"``, the
    one ``record``'s handle file was prepared with."""
    from shapehandles.data.meshes import up_rotation

    return load_handles(record).frame.rotation.T if up == "record" else up_rotation(up, points)


def parse_all(model, shapes, work: Path, steps: int, up: str, front: str | None = None, views: int = 1,
              revive: bool = False) -> dict[str, float]:
    """Write the plain and the refined parse of every mesh; seconds per shape of each step."""
    from shapehandles.apps.parse import parse_surface
    from shapehandles.apps.refine import RefineSettings

    t_parse = t_refine = 0.0
    for stem, record, mesh in shapes:
        t0 = time.perf_counter()
        points = read_points(mesh, num_samples=10_000, seed=0)
        q = turned(points, record, up)
        t_read = time.perf_counter() - t0
        parsed = parse_surface(model, points, q, seed=0, refine=RefineSettings(steps=steps, seed=0, revive=revive), front=front,
                              views=views)
        t_parse, t_refine = t_parse + t_read + parsed.seconds["parse"], t_refine + parsed.seconds["refine"]
        for name, h in (("parse", parsed.handles), ("refine", parsed.refined)):
            save_handles(h, work / name / f"{stem}.json")
    return {"parse": t_parse / len(shapes), "refine": t_refine / len(shapes)}


def evaluate(pred: Path, gt: Path) -> dict[str, float]:
    """``shapehandles evaluate``'s means over the meshes it could score, and the ids it could not
    (exit 2 with a report: a mesh without an inside has no IoU under protocol v1)."""
    out = pred.parent / f"{pred.name}_report.json"
    run = subprocess.run([sys.executable, "-m", "shapehandles.cli.main", "evaluate", "--pred", str(pred), "--gt",
                          str(gt), "--out", str(out), "--quiet"], capture_output=True, text=True)
    if run.returncode not in (0, 2) or not out.is_file():
        raise SystemExit(f"evaluate failed on {pred}: {run.stderr.strip()[-500:]}")
    report = json.loads(out.read_text())
    rows = report["rows"]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("iou", "chamfer_l1", "fscore", "handles")}
    return {**mean, "n": len(rows), "failed": sorted(f["id"] for f in report.get("failed", []))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, nargs="+", required=True, help="one or more prepared datasets, pooled")
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--model", help="a shipped model (shapehandles models)")
    who.add_argument("--checkpoint", type=Path)
    ap.add_argument("--split", default="test", choices=SPLITS,
                    help="the held-out split (heldout: val + test); 'all' for a dataset the model never saw")
    ap.add_argument("--up", default="record", choices=("record", *UP_CHOICES),
                    help="how each mesh is turned before parsing: as its record was prepared, or parse's --up")
    ap.add_argument("--front", default="keep", choices=("keep", "auto"),
                    help="auto: turn each upright mesh's estimated front to the model's (parse --front auto)")
    ap.add_argument("--facing", default="z", choices=("z", "x", "-z", "-x"),
                    help="with --checkpoint: the front its training shapes faced (a shipped model's card says)")
    ap.add_argument("--steps", type=int, default=None, help="refine steps (default: parse --refine's)")
    ap.add_argument("--views", type=int, default=1, help="views parsed per mesh, the best kept (parse --views)")
    ap.add_argument("--revive", action="store_true", help="refine with the switched-off handles as candidates too (parse --refine --revive)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/table1"))
    args = ap.parse_args()
    from shapehandles.apps.refine import RefineSettings
    from shapehandles.pretrained import shipped

    if args.model:
        chosen = {m.name: m for m in shipped()}[args.model]
        model, label, facing = load_checkpoint(chosen.weights, device="cpu"), f"shipped `{args.model}`", chosen.front
    else:
        model, label, facing = load_checkpoint(args.checkpoint, device="cpu"), f"checkpoint `{args.checkpoint}`", args.facing
    steps = RefineSettings().steps if args.steps is None else args.steps
    shapes = pooled(args.data, args.split)
    work = args.work
    shutil.rmtree(work, ignore_errors=True)
    for sub in ("gt", "supervision"):
        (work / sub).mkdir(parents=True)
    for stem, f, mesh in shapes:
        (work / "gt" / f"{stem}{mesh.suffix}").symlink_to(mesh.absolute())
        shutil.copyfile(f, work / "supervision" / f"{stem}.json")
    seconds = parse_all(model, shapes, work, steps, args.up, facing if args.front == "auto" else None,
                        args.views, args.revive)
    scores = {name: evaluate(work / name, work / "gt") for name in ("parse", "refine", "supervision")}
    category = "/".join(sorted({str(load_handles(f).meta.get("category", "?")) for _, f, _ in shapes}))
    write_section(label, args, category, model.handle_type.name, steps, scores, seconds, len(shapes))


def write_section(label, args, category, handle_type, steps, scores, seconds, n) -> None:
    sup = scores["supervision"]["iou"]
    names = " + ".join(f"`{d.name}`" for d in args.data)
    turn = ("" if args.up == "record" else f", parsed with --up {args.up}") + ("" if args.front == "keep" else " --front auto") + (
        "" if args.views == 1 else f", best of {args.views} views") + (", refined with --revive" if args.revive else "")
    head = f"## {category}, {handle_type}: {label} on {names} ({args.split}, {n} meshes{turn})"
    flags = "".join(f" --{k} {getattr(args, k)}" for k, default in (("split", "test"), ("up", "record"), ("front", "keep"), ("facing", "z"), ("views", 1))
                    if getattr(args, k) != default)
    lines = [head, "",
             f"`.venv/bin/python benchmarks/exp_table1.py --data {' '.join(map(str, args.data))} "
             f"{'--model ' + args.model if args.model else '--checkpoint ' + str(args.checkpoint)}{flags}"
             f"{' --revive' if args.revive else ''}` ({machine()},"
             f" load {os.getloadavg()[0]:.1f}). Protocol v1 against the meshes; Chamfer-L1 in the canonical frame"
             " (radius 1).", "",
             "| | IoU | Chamfer-L1 | F-score@0.02 | handles | s / shape | IoU / supervision's |",
             "|---|---|---|---|---|---|---|"]
    for name, text, sec in (("parse", "parse", seconds["parse"]), ("refine", f"parse --refine{' --revive' if args.revive else ''} ({steps} steps)",
                            seconds["parse"] + seconds["refine"]), ("supervision", "its supervision", None)):
        s = scores[name]
        lines.append(f"| {text} | {s['iou']:.3f} | {s['chamfer_l1']:.4f} | {s['fscore']:.3f} | {s['handles']:.1f}"
                     f" | {'' if sec is None else f'{sec:.2f}'} | {s['iou'] / sup:.2f} |")
    paper = next((PAPER[(c, handle_type)] for c in category.split("/") if (c, handle_type) in PAPER), None)
    failed = sorted({i for s in scores.values() for i in s["failed"]})
    if failed:
        lines += ["", f"Scored on {scores['parse']['n']} of the {n}: protocol v1 cannot score a mesh without an inside"
                  f" ({', '.join(failed)})."]
    lines += ["", f"The paper's Table 1, as reported (its data and protocol): {paper if paper else 'none'}.", ""]
    text = RESULTS.read_text() if RESULTS.exists() else "# Table 1 on real meshes\n\n"
    text = re.sub(rf"{re.escape(head)}\n.*?(?=\n## |\Z)", "", text, flags=re.S).rstrip("\n") + "\n\n"
    atomic.write_text(RESULTS, text + "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
