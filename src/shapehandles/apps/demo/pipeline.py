"""The demo's six steps in order (:func:`run`), its progress lines and its summary."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from shapehandles import atomic
from shapehandles.apps.demo.config import DemoConfig, Schedule
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import load_handles


def say(msg: str) -> None:
    print(f"[demo] {msg}", file=sys.stderr, flush=True)


def prepare_data(cfg: DemoConfig, sched: Schedule, items: list, out: Path) -> tuple[Path, Path]:
    """Cuboids from parts for every shape, sphere-meshes for a few; returns both folders."""
    from shapehandles.data.prepare import RecordSettings, prepare

    workers = min(2, os.cpu_count() or 1)
    cub = out / "data" / "cuboids"
    say(f"1/6 preparing {len(items)} {cfg.source} shapes: PCA cuboids of their parts + 1024-point clouds")
    m = prepare(items, RecordSettings(source=cfg.source, handles="cuboid", seed=cfg.seed), cub, workers=workers)
    if m["counts"]["done"] < 4:
        raise ShapeHandlesError(f"only {m['counts']['done']} shapes could be prepared; see {cub / 'manifest.json'}")
    sph = out / "data" / "sphere_meshes"
    few = items[: sched.sphere_meshes]
    if few:
        say(f"    sphere-meshes (adaptive 10-40 spheres, Hausdorff < 0.2) for {len(few)} shapes")
        prepare(few, RecordSettings(source=cfg.source, handles="sphere_mesh", seed=cfg.seed), sph, workers=workers)
    return cub, sph


def train_models(cfg: DemoConfig, sched: Schedule, data: Path, out: Path) -> tuple[Path, Path]:
    """The VAE trains in a child process (:mod:`.background`) while the parser trains here, half the cores each."""
    from shapehandles import threads
    from shapehandles.apps.demo.background import background_training, has_checkpoint
    from shapehandles.train import preset, run

    common = {"data": data, "seed": cfg.seed, "device": cfg.device}
    vae_cfg = preset("cuboid-vae", out=out / "runs" / "vae", iterations=sched.vae_iterations,
                     checkpoint_every=max(50, sched.vae_iterations // 4), **common)
    parser_cfg = preset("cuboid-parse", out=out / "runs" / "parser", iterations=sched.parser_iterations,
                        checkpoint_every=max(50, sched.parser_iterations // 4), num_points=sched.parser_points,
                        batch_size=sched.parser_batch, **common)
    atomic.ensure_writable_dir(vae_cfg.out)
    say(f"2/6 training a cuboid VAE ({sched.vae_iterations} it/stage, alternating) in the background "
        f"and a cuboid parser ({sched.parser_iterations} it/stage, {sched.parser_points} points) here")
    with background_training(vae_cfg, threads.threads_for(2)) as vae:
        with threads.torch_threads(threads.threads_for(2)):
            run(parser_cfg, progress=True, resume=has_checkpoint(parser_cfg.out))
        if vae.running():
            say("    parser done; waiting for the VAE (progress: " + str(vae_cfg.out / "metrics.jsonl") + ")")
        while vae.running():
            vae.wait(2.0)
            step = _last_step(vae_cfg.out / "metrics.jsonl")
            print(f"\r[demo]     VAE iteration {step}/{2 * sched.vae_iterations}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
    vae.check("VAE training")
    return vae_cfg.out / "checkpoint.safetensors", parser_cfg.out / "checkpoint.safetensors"


def shipped_step(cfg: DemoConfig, sched: Schedule, demo_meshes: dict[str, list[Path]],
                 out: Path) -> tuple[dict[str, Any] | None, dict[str, Path]]:
    """Held-out meshes parsed and refined by the shipped parsers (:mod:`.shipped`; ``demo_meshes``, the
    demo's own held-out meshes by category, stand in where real data are missing): the summary and figure."""
    from shapehandles.apps.demo.figures import shipped_figure
    from shapehandles.apps.demo.shipped import choose_targets, model_means, parse_with_shipped, step_summary
    from shapehandles.pretrained import shipped

    models = shipped() if cfg.shipped else []
    if not models:
        say(f"4/6 skipped: parsing with the shipped parsers ({'none ship' if cfg.shipped else '--no-shipped'})")
        return None, {}
    targets, notes = choose_targets(models, demo_meshes, cfg.source != "procedural", sched)
    result = step_summary(targets, notes)
    say(f"4/6 parsing {len(targets)} held-out {result['meshes']} meshes with the shipped parsers "
        f"({', '.join(m.name for m in models)}) as parse --up U --refine does")
    for cat, note in notes.items():
        say(f"    {cat}: {note['what']}")
    result["rows"] = parse_with_shipped(targets, models, out / "shipped")
    result["models"] = model_means(result["rows"])
    for name, m in result["models"].items():
        say(f"    {name}: {_ious(m)} on {m['n']} meshes; {m['seconds']['parse']:.2f} s + {m['seconds']['refine']:.2f} s each")
    title = f"shipped parsers on held-out {result['meshes']} meshes" + (" (real data not found)" if result["data_root"] else "")
    return result, shipped_figure(result["rows"], title, out)


def _by_category(records: list, mesh_dir: Path) -> dict[str, list[Path]]:
    """The meshes ``mesh_dir/<id>.obj`` of ``records`` by their category."""
    meshes: dict[str, list[Path]] = {}
    for rec in records:
        meshes.setdefault(rec.meta.get("category"), []).append(mesh_dir / f"{rec.meta['id']}.obj")
    return meshes


def _ious(means: dict[str, Any]) -> str:
    return f"IoU {means['parse_iou']:.3f} parsed, {means['refined_iou']:.3f} refined ({means['refine_steps']} steps)"


def _last_step(metrics: Path) -> int:
    try:
        lines = metrics.read_text().strip().splitlines()
        return int(json.loads(lines[-1])["step"]) if lines else 0
    except (OSError, ValueError, KeyError):
        return 0


def run(cfg: DemoConfig) -> dict[str, Any]:
    """The whole demo; returns the summary also written to ``OUTPUT/summary.json``."""
    from shapehandles.apps.demo.evaluation import evaluate_parser, test_records
    from shapehandles.apps.demo.figures import app_figures, data_figures, overview_figure
    from shapehandles.apps.outputs import load_model
    from shapehandles.data.prepare import list_source
    from shapehandles.data.sources import get_source
    from shapehandles.viz.export import export_handles

    t0 = time.perf_counter()
    sched = cfg.schedule()
    out = atomic.ensure_writable_dir(cfg.output)
    say(f"writing to {out}  ({'quick' if cfg.quick else 'full'} schedule: {dataclasses.asdict(sched)})")
    _, items = list_source(cfg.source, cfg.root, sched.shapes, cfg.seed)
    cub, sph = prepare_data(cfg, sched, items, out)
    t_data = time.perf_counter()
    vae_ckpt, parser_ckpt = train_models(cfg, sched, cub, out)
    t_train = time.perf_counter()
    tests = test_records(cub)
    say(f"3/6 parsing {len(tests)} held-out shapes from their point clouds and scoring them against the meshes")
    reports = evaluate_parser(parser_ckpt, tests, cub, get_source(cfg.source), items, out)
    shipped, shipped_pics = shipped_step(cfg, sched, _by_category(tests, out / "eval" / "gt"), out)
    say("5/6 sampling, interpolating, completing and editing with the VAE")
    pics = app_figures(load_model(vae_ckpt, "the demo"), tests, out, cfg.seed)
    pics.update(data_figures(out / "parses", out / "eval" / "gt", sph, out))
    pics.update(shipped_pics)
    pics.update(overview_figure(pics, out))
    say("6/6 exporting meshes and writing the summary")
    glb = atomic.ensure_writable_dir(out / "exports")
    for p in sorted((out / "parses").glob("*.json"))[:8]:
        hs = load_handles(p)
        if hs.num_existing > 0:
            export_handles(hs, glb / f"parse_{p.stem}.glb")
    means = {k: r["categories"].get("all", {}) for k, r in reports.items()}
    summary = {
        "source": cfg.source, "schedule": dataclasses.asdict(sched), "quick": cfg.quick, "seed": cfg.seed,
        "seconds": {"data": round(t_data - t0, 1), "training": round(t_train - t_data, 1),
                    "total": round(time.perf_counter() - t0, 1)},
        "checkpoints": {"vae": str(vae_ckpt), "parser": str(parser_ckpt)},
        "metrics": means, "shipped": shipped, "figures": {k: str(v) for k, v in pics.items()},
        "note": "the schedule is far shorter than the paper's 2 x 5000 iterations; numbers are a demo, not a result",
    }
    atomic.write_text(out / "summary.json", json.dumps(summary, indent=1, default=str) + "\n")
    _print_summary(summary, out, reports)
    return summary


def _print_shipped(shipped: dict[str, Any] | None) -> None:
    """The shipped parsers' mean IoUs, saying what the meshes were (procedural ones are not real)."""
    if shipped is None:
        return
    meshes = shipped["meshes"].replace("procedural", "procedural (not real)")
    where = f"; real data were not found at {shipped['data_root']}" if shipped["data_root"] else ""
    print(f"  shipped parsers on {len({r['mesh'] for r in shipped['rows']})} held-out {meshes} meshes{where}:")
    for name, means in shipped["models"].items():
        print(f"    {name + ':':30s}{_ious(means)}")
    print(f"    handle files: {Path(shipped['rows'][0]['parse']['file']).parent.parent}/<model>/<mesh>(.refined).json"
          if shipped["rows"] else "    nothing parsed")


def _print_summary(summary: dict[str, Any], out: Path, reports: dict[str, Any]) -> None:
    iou = {k: r["categories"].get("all", {}).get("iou") for k, r in reports.items()}
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"\nshapehandles demo finished in {summary['seconds']['total']:.0f} s ({summary['seconds']['training']:.0f} s training)")
    print(f"  held-out IoU (100k points): parser {fmt(iou.get('parser'))}, its supervision (PCA cuboids) {fmt(iou.get('supervision'))}")
    print(f"  metrics:      {out / 'eval' / 'parser.md'}  {out / 'eval' / 'supervision.md'}")
    _print_shipped(summary["shipped"])
    for name, path in summary["figures"].items():
        print(f"  {name + ':':34s}{path}")
    print(f"  handle files: {out / 'samples'}  {out / 'interpolation'}  {out / 'completion'}  {out / 'editing'}  {out / 'parses'}")
    print(f"  meshes (GLB): {out / 'exports'} and beside every handle file")
    print(f"  checkpoints:  {summary['checkpoints']['vae']}  {summary['checkpoints']['parser']}")
    print("\nnext:")
    print(f"  shapehandles editor {out / 'editing' / 'original.json'} --checkpoint {summary['checkpoints']['vae']}"
          "   # edit in the browser")
    print(f"  shapehandles sample --checkpoint {summary['checkpoints']['vae']} -n 16 -o samples/")
    print(f"  shapehandles parse YOUR_MESH.obj --checkpoint {summary['checkpoints']['parser']} -o parsed.json")
