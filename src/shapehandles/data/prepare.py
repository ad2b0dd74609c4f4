"""Prepare a dataset: one record per shape (handles + point cloud) and a manifest.

Layout of ``OUT`` (fixed; the dataset, training and evaluation read it)::

    OUT/settings.json                 # the settings that shape the records (checked on resume)
    OUT/shapes/<id>.points.npy        # float32 (N, 3) surface points, canonical frame
    OUT/shapes/<id>.json              # shapehandles/1 handle file; meta: id, category, source, split, ...
    OUT/failed/<id>.json              # why a shape failed (removed once it succeeds)
    OUT/manifest.json                 # counts, failures with reasons, the exact settings

Every file is written atomically and the points come before the JSON, so a record's JSON
is its "done" marker: a rerun skips shapes whose JSON exists and retries failed ones, and a
run killed half-way resumes to the same records as an uninterrupted one (every random draw
is seeded from ``(seed, shape id)``, never from the order of processing). One bad shape
never stops the run, but a write that fails (a full disk) stops it, naming the path; the
records written so far stay valid and a rerun resumes. Arguments are checked before anything
is created, and a run that leaves its share with no record at all fails. ``shard=(i, n)``
takes every n-th shape starting at ``i`` (0-based), so a job array can split the work; the
manifest always describes the whole folder. A shape that runs past ``timeout`` seconds is
recorded as failed ("timed out after N s") and the run goes on; a rerun retries it. Worker processes die with the command
(:mod:`shapehandles.data.workers`).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import time
from collections import Counter
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shapehandles import __version__, atomic
from shapehandles.data.cuboids import CuboidFitConfig, fit_part_cuboids, keep_largest
from shapehandles.data.meshes import turn_front, turn_up
from shapehandles.data.points import shape_points
from shapehandles.data.sources import Item, load_shape
from shapehandles.data.sources.base import seeded_split, unit_hash
from shapehandles.data.superquadrics import SuperquadricFitConfig, fit_part_superquadrics
from shapehandles.data.workers import TimedOut, check_parent, preload_native, run_guarded, start_pool, stop_pool, time_limit
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, save_handles
from shapehandles.threads import beside
from shapehandles.up_axis import UP_CHOICES

HANDLE_KINDS = ("cuboid", "superquadric", "sphere_mesh")
# what each kind of supervision writes into the handle files (and the manifest's handle_type)
HANDLE_TYPES = {"cuboid": "cuboid", "superquadric": "superquadric", "sphere_mesh": "sphere_triangle"}
PART_KINDS = ("cuboid", "superquadric")  # fitted per part: they need a part segmentation
MANIFEST_FORMAT = "shapehandles-dataset/1"
SPHERE_MESH_STATS = ("num_spheres", "hausdorff", "mean_distance", "met_bound")
DEFAULT_TIMEOUT = 300.0  # seconds per shape: the slowest shared real mesh takes far less; a hang does not end


@dataclass(frozen=True)
class RecordSettings:
    """Everything that changes a record's content (a resumed run must use the same)."""

    source: str
    handles: str = "cuboid"  # "cuboid" or "superquadric" (from part segmentations), or "sphere_mesh"
    points: int = 1024
    seed: int = 0
    max_cuboids: int = 30  # the paper keeps the 30 largest boxes by volume (superquadrics: the same)
    min_spheres: int = 10  # sphere-mesh stopping rule (paper Sec. 4.1)
    max_spheres: int = 40
    hausdorff: float = 0.2
    sphere_samples: int = 10000
    up: str = "y"  # the source meshes' up axis (shapehandles.up_axis)
    front: str = "keep"  # "auto": each upright mesh turned so that its estimated front faces +Z
    split_parts: float = 0.0  # 0: one box per part (the paper); r in (0, 1): split coarse parts (data.cuboids.split_part)

    def check(self) -> None:
        if self.handles not in HANDLE_KINDS:
            raise ShapeHandlesError(f"--handles must be one of {', '.join(HANDLE_KINDS)}, got {self.handles!r}")
        if self.points < 1:
            raise ShapeHandlesError(f"--points must be at least 1, got {self.points}")
        if self.max_cuboids < 1:
            raise ShapeHandlesError(f"--max-cuboids must be at least 1, got {self.max_cuboids}")
        if self.handles in PART_KINDS and self.source == "shapenet":
            raise ShapeHandlesError(f"ShapeNet has no part segmentations: use --handles sphere_mesh (or PartNet for {self.handles}s)")
        if self.up not in UP_CHOICES:
            raise ShapeHandlesError(f"--up must be one of {', '.join(UP_CHOICES)}, got {self.up!r}")
        if self.up != "y" and self.source in ("grass", "shapeassembly"):
            raise ShapeHandlesError(f"{self.source} boxes are Y-up and have no meshes: drop --up")
        if self.front not in ("keep", "auto"):
            raise ShapeHandlesError(f"--front must be keep or auto, got {self.front!r}")
        if self.front != "keep" and self.source in ("grass", "shapeassembly"):
            raise ShapeHandlesError(f"{self.source} boxes face one way already and have no meshes: drop --front")
        CuboidFitConfig(split_ratio=self.split_parts).check()
        if not (self.hausdorff > 0 and self.min_spheres <= self.max_spheres):
            raise ShapeHandlesError(f"--hausdorff must be > 0 and --max-spheres at least {self.min_spheres}, "
                                    f"got {self.hausdorff} and {self.max_spheres}")
        paper = RecordSettings(self.source)
        if self.handles != "sphere_mesh" and (self.hausdorff, self.max_spheres) != (paper.hausdorff, paper.max_spheres):
            raise ShapeHandlesError("--hausdorff and --max-spheres set the sphere-mesh supervision: use them with --handles sphere_mesh")
        if self.split_parts and (self.handles not in PART_KINDS or self.source in ("grass", "shapeassembly")):
            what = f"{self.source} gives its boxes" if self.handles in PART_KINDS else "sphere-meshes have no parts"
            raise ShapeHandlesError(f"--split-parts splits the parts of segmented meshes ({what}): drop it")


def item_seed(settings: RecordSettings, shape_id: str) -> int:
    return int(unit_hash("record", settings.seed, shape_id) * 2**31)


def shape_split(item: Item, seed: int) -> tuple[str, str]:
    """The item's split and how it was chosen."""
    if item.split:
        return item.split, "official"
    return seeded_split(item.id, seed), f"seeded 80/10/10 (seed {seed})"


def _json_safe(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _sphere_mesh_handles(shape, settings: RecordSettings, seed: int) -> tuple[HandleSet, dict[str, Any]]:
    try:
        from shapehandles.data.spheremesh import compute_sphere_mesh
    except ImportError as e:
        raise ShapeHandlesError(f"sphere-mesh supervision is not available in this install ({e})") from None
    res = compute_sphere_mesh(
        shape.mesh.vertices, shape.mesh.faces, min_spheres=settings.min_spheres, max_spheres=settings.max_spheres,
        hausdorff=settings.hausdorff, samples=settings.sphere_samples, seed=seed,
    )
    # Deterministic diagnostics only (no timings), so a resumed run writes identical records.
    stats = {k: _json_safe(getattr(res, k)) for k in SPHERE_MESH_STATS if hasattr(res, k)}
    return res.handles, stats


def _missing_segmentation(item: Item, handles: str) -> ShapeHandlesError:
    hint = f" (put one integer per face in {Path(item.path).with_suffix('.seg').name})" if item.source == "folder" else ""
    return ShapeHandlesError(f"{item.path or item.id}: {handles}s need a part segmentation and this shape has none{hint}")


def make_record(item: Item, settings: RecordSettings) -> tuple[HandleSet, np.ndarray]:
    """Load one shape and compute its handles and point cloud (canonical frame)."""
    shape = load_shape(item)
    mesh = turn_up(shape.mesh, settings.up)
    shape = dataclasses.replace(shape, mesh=turn_front(mesh) if settings.front == "auto" else mesh)
    seed = item_seed(settings, item.id)
    points_when_ready = beside(lambda: shape_points(shape, settings.points, seed))  # overlaps the handles' work
    extra: dict[str, Any] = {}
    cuboid_cfg = CuboidFitConfig(max_cuboids=settings.max_cuboids, split_ratio=settings.split_parts)
    if settings.handles == "cuboid" and shape.cuboids is not None:
        hs = shape.cuboids
        kept = keep_largest(hs.params, settings.max_cuboids)
        extra["boxes"] = int(len(hs.params))
        hs = HandleSet("cuboid", kept, meta=dict(hs.meta))
    elif settings.handles in PART_KINDS:
        if shape.labels is None:
            raise _missing_segmentation(item, settings.handles)
        if settings.handles == "cuboid":
            hs, _ = fit_part_cuboids(shape.mesh.vertices, shape.mesh.faces, shape.labels, cuboid_cfg)
        else:
            hs, _ = fit_part_superquadrics(
                shape.mesh.vertices, shape.mesh.faces, shape.labels, SuperquadricFitConfig(cuboid_cfg), seed
            )
    else:
        hs, extra = _sphere_mesh_handles(shape, settings, seed)
    if len(hs.existing()) == 0:
        raise ShapeHandlesError(f"{item.path or item.id}: no handles were produced")
    points = points_when_ready()
    split, rule = shape_split(item, settings.seed)
    meta = {
        **hs.meta, **shape.meta, **extra,
        "id": item.id, "category": item.category, "source": item.source, "split": split, "split_rule": rule,
        "source_path": os.path.abspath(item.path) if item.path else item.path,  # findable from any folder
        **({"source_index": item.index} if item.source == "grass" else {}),
    }
    record = HandleSet(hs.type, hs.params, hs.existence, shape.mesh.frame, _json_safe(meta))
    return record, points


def record_paths(out: Path, shape_id: str) -> tuple[Path, Path, Path]:
    """``(json, points, failure marker)`` paths of one shape's record."""
    return out / "shapes" / f"{shape_id}.json", out / "shapes" / f"{shape_id}.points.npy", out / "failed" / f"{shape_id}.json"


def process_item(item: Item, settings: RecordSettings, out: Path, timeout: float | None = None) -> tuple[str, str | None]:
    """Write one record (points first, JSON last) or a failure marker; returns ``(id, reason | None)``.

    A shape that cannot be made, or not within ``timeout`` seconds, is that shape's failure; a
    write that fails is not, and raises.
    """
    js, pts, fail = record_paths(out, item.id)
    try:
        with time_limit(timeout):
            record, points = make_record(item, settings)
    except (Exception, TimedOut) as e:  # noqa: BLE001 - one bad shape never stops the run
        if isinstance(e, TimedOut):
            reason = f"timed out after {timeout:g} s"
        else:
            reason = str(e) if isinstance(e, ShapeHandlesError) else f"{type(e).__name__}: {e}"
        reason = " ".join(reason.split())[:500]
        check_parent()
        atomic.write_text(fail, json.dumps({"id": item.id, "source": item.source, "path": item.path, "reason": reason}) + "\n")
        return item.id, reason
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(points, dtype=np.float32))
    check_parent()
    atomic.write_bytes(pts, buf.getvalue())
    check_parent()
    save_handles(record, js)
    fail.unlink(missing_ok=True)
    return item.id, None


_ADDED_SETTINGS = {"up": "y", "front": "keep", "split_parts": 0.0}  # settings newer than some folders, with the value those were prepared with


def _check_settings(out: Path, settings: RecordSettings) -> None:
    """Refuse a folder prepared with other settings (nothing is written here)."""
    f = out / "settings.json"
    if not f.is_file():
        return
    mine = dataclasses.asdict(settings)
    try:
        theirs = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ShapeHandlesError(f"{f}: cannot read the settings of the earlier run ({e})") from None
    diff = [k for k in mine if theirs.get(k, _ADDED_SETTINGS.get(k)) != mine[k]]
    if diff:
        k = diff[0]
        raise ShapeHandlesError(
            f"{out} was prepared with {k}={theirs.get(k)!r}, not {mine[k]!r}: use the same settings or a new folder"
        )


def list_source(source: str, root: Path | None = None, count: int = 1000, seed: int = 0,
                categories: tuple[str, ...] = (), category: str | None = None,
                category_map: str | None = None) -> tuple[Path | None, list[Item]]:
    """The root used and the items of ``source`` (``prepare`` and the demo list through here).

    Procedural items are generated (``count`` of them from ``seed``, all categories unless
    ``categories``); any other source is listed from ``root`` (default: the source's default
    root, an error when it does not exist) and filtered to ``categories``. ``category`` and
    ``category_map`` name the folder source's categories (:mod:`shapehandles.data.sources.folder`).
    """
    from shapehandles.data.procedural import CATEGORIES
    from shapehandles.data.sources import get_source

    src = get_source(source)
    naming = {k: v for k, v in (("category", category), ("category_map", category_map)) if v is not None}
    if naming and source != "folder":
        raise ShapeHandlesError(f"--{next(iter(naming)).replace('_', '-')} applies to the folder source only, not {source!r}")
    if source == "procedural":
        return root, src.list_items(count, seed, tuple(categories) or CATEGORIES)
    if root is None:
        if not hasattr(src, "default_root"):
            raise ShapeHandlesError(f"--root is required for source {source!r}")
        root = src.default_root()
        if not root.exists():
            raise ShapeHandlesError(f"no {source} data at {root}: pass --root or set SHAPEHANDLES_DATA")
    items = src.list_items(root, **naming)
    if categories:
        items = [it for it in items if it.category in categories]
        if not items:
            raise ShapeHandlesError(f"no {source} shapes in categories {', '.join(categories)}")
    return root, items


def select_shard(items: list[Item], shard: tuple[int, int] | None) -> list[Item]:
    if shard is None:
        return items
    i, n = shard
    if n < 1 or not 0 <= i < n:
        raise ShapeHandlesError(f"--shard must be i/n with 0 <= i < n, got {i}/{n}")
    return items[i::n]


def prepare(
    items: list[Item],
    settings: RecordSettings,
    out: str | os.PathLike,
    workers: int = 1,
    shard: tuple[int, int] | None = None,
    progress: bool = True,
    run_info: dict[str, Any] | None = None,
    timeout: float | None = DEFAULT_TIMEOUT,
) -> dict[str, Any]:
    """Write the records of ``items`` (this shard's share) into ``out`` and rebuild its manifest.

    ``timeout``: seconds per shape (``None`` or 0: no limit). Raises :class:`ShapeHandlesError`
    before creating anything for a bad argument, and after the manifest when this share has no
    record at all (every shape failed).
    """
    from tqdm import tqdm

    settings.check()
    if workers < 1:
        raise ShapeHandlesError(f"--workers must be at least 1, got {workers}")
    if timeout is not None and not (timeout >= 0 and np.isfinite(timeout)):
        raise ShapeHandlesError(f"--timeout must be a number of seconds >= 0 (0: no limit), got {timeout}")
    mine = select_shard(items, shard)
    if not mine:
        raise ShapeHandlesError(f"--shard {shard[0]}/{shard[1]} selects none of the {len(items)} shapes"
                                if shard and items else "no shapes to prepare")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ShapeHandlesError(f"output path {out} exists and is not a folder")
    _check_settings(out, settings)
    for d in (out, out / "shapes", out / "failed"):
        atomic.ensure_writable_dir(d)
    if not (out / "settings.json").is_file():
        atomic.write_text(out / "settings.json", json.dumps(dataclasses.asdict(settings), indent=1) + "\n")
    todo = [it for it in mine if not record_paths(out, it.id)[0].is_file()]
    t0 = time.time()
    bar = tqdm(total=len(todo), desc=f"prepare {settings.source}", unit="shape", disable=not progress, dynamic_ncols=True)
    try:
        failed_now = _process_all(todo, settings, out, workers, bar.update, timeout or None)
    finally:
        bar.close()
    info = {"workers": workers, "shard": f"{shard[0]}/{shard[1]}" if shard else None, "timeout": timeout or None, "processed": len(todo),
            "failed_this_run": failed_now, "seconds": round(time.time() - t0, 3), **(run_info or {})}
    manifest = write_manifest(out, items, settings, info)
    if not any(record_paths(out, it.id)[0].is_file() for it in mine):
        ids = {it.id for it in mine}
        first = next((f for f in manifest["failures"] if f.get("id") in ids), {"id": "?", "reason": "?"})
        raise ShapeHandlesError(f"no shape could be prepared ({len(mine)} failed; first {first['id']}: "
                                f"{first['reason']}; all reasons in {out / 'manifest.json'})")
    return manifest


def _process_all(todo: list[Item], settings: RecordSettings, out: Path, workers: int, step, timeout: float | None) -> int:
    """Process ``todo`` here or in a pool of ``workers``; returns how many failed. ``step()`` per shape."""
    failed = 0
    if workers == 1 or len(todo) <= 1:
        if todo:
            preload_native()  # see there: a Ctrl-C during this import would abort instead of stopping cleanly
        for it in todo:
            failed += process_item(it, settings, out, timeout)[1] is not None
            step()
        return failed
    pool = start_pool(min(workers, len(todo)))
    try:
        futures = {pool.submit(run_guarded, process_item, it, settings, out, timeout): it for it in todo}
        for fut, it in futures.items():
            try:
                failed += fut.result()[1] is not None
            except BrokenProcessPool:
                failed += 1
                atomic.write_text(record_paths(out, it.id)[2], json.dumps(
                    {"id": it.id, "source": it.source, "path": it.path, "reason": "a worker process died"}) + "\n")
            step()
    except BaseException:  # Ctrl-C, SIGTERM, a failed write: no worker may go on
        stop_pool(pool)
        raise
    pool.shutdown()
    return failed


def write_manifest(out: Path, items: list[Item], settings: RecordSettings, run: dict[str, Any]) -> dict[str, Any]:
    """Rebuild ``manifest.json`` from what is on disk for the full list of ``items``."""
    done, failures = [], []
    by_split: Counter[str] = Counter()
    by_cat: Counter[str] = Counter()
    handles = 0
    dropped = 0
    for it in items:
        js, _, fail = record_paths(out, it.id)
        if js.is_file():
            meta = json.loads(js.read_text(encoding="utf-8"))
            m = meta.get("meta", {})
            done.append(it.id)
            by_split[m.get("split", "?")] += 1
            by_cat[m.get("category", "?")] += 1
            handles += len(meta.get("params", []))
            dropped += int(m.get("dropped_boxes", 0))
        elif fail.is_file():
            try:
                failures.append(json.loads(fail.read_text(encoding="utf-8")))
            except (OSError, json.JSONDecodeError):
                failures.append({"id": it.id, "reason": "unreadable failure marker"})
    manifest = {
        "format": MANIFEST_FORMAT,
        "shapehandles_version": __version__,
        "settings": dataclasses.asdict(settings),
        "handle_type": HANDLE_TYPES[settings.handles],
        "counts": {"total": len(items), "done": len(done), "failed": len(failures),
                   "pending": len(items) - len(done) - len(failures), "handles": handles},
        "by_split": dict(sorted(by_split.items())),
        "by_category": dict(sorted(by_cat.items())),
        "failures": failures,
        "last_run": run,
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if settings.source == "grass":
        manifest["counts"]["dropped_degenerate_boxes"] = dropped
    atomic.write_text(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return manifest
