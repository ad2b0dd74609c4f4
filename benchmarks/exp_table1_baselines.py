"""Table 1 with its baselines (#16): supervised parsers, unsupervised parsers and the direct fit, on
the same held-out real meshes, in one table per category.

Every ``--method LABEL=KIND:WHAT`` runs on exactly the same meshes: the ``--split`` records (default
``test``) of one or more prepared datasets, pooled, that name their mesh (``meta.source_path``;
:func:`exp_table1.pooled`). ``KIND`` is ``model`` (a shipped parser, ``shapehandles models``),
``checkpoint`` (a parser's run folder or checkpoint file) or ``fit`` (``shapehandles fit``'s direct
optimisation, ``WHAT`` its primitive: ``cuboid`` or ``superquadric``). A parser sees what
``shapehandles parse --up U`` gives it (10,000 surface samples, seed 0, turned as
:func:`exp_table1.turned` does) and its handles are turned back into the mesh's frame; the fit
sees the mesh Y-up as stored, with its defaults (K = 16). Seconds per shape are wall time in this
process: sampling + parse for a parser (``+ refine`` rows, with ``--refine``: plus
``parse --refine``'s refinement), mesh load + fit for the fit. Every parse is scored against its
mesh by ``evaluate_pair`` (protocol v1, what ``shapehandles evaluate`` runs; the handle files are
kept under ``--work`` for it) and written, with the reported numbers beside ours and the
supervised / unsupervised IoU ratios, as one section per category of
``benchmarks/results/table1_baselines.md`` (a rerun replaces its category's section), under a
summary of every category's IoUs.

    .venv/bin/python benchmarks/exp_table1_baselines.py --category chair --data COSEG_DIR \\
        --method "supervised cuboid=model:chair-cuboid" --method "fit superquadric=fit:superquadric" [--refine]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from exp_table1 import PAPER, SPLITS, pooled, turned  # noqa: E402

from shapehandles import atomic  # noqa: E402
from shapehandles.errors import ShapeHandlesError  # noqa: E402
from shapehandles.eval.report import machine  # noqa: E402
from shapehandles.handle_file import HandleSet, load_handles, save_handles  # noqa: E402
from shapehandles.up_axis import UP_CHOICES  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "table1_baselines.md"
CATEGORIES = ("chair", "airplane", "animal", "table")
SOURCES = ("model", "checkpoint", "fit")
METRICS = ("iou", "voxel_iou", "chamfer_l1", "fscore", "handles", "seconds")
# As reported, on their data and protocol: the paper's Table 1 (PAPER) and the baselines' numbers it
# prints beside them (Tulsiani 2017 cuboids, Paschalidou 2019 superquadrics; ../shared/docs/anchors.md §0).
BASELINES = {"cuboid": ("Tulsiani 2017", {"chair": 0.129, "airplane": 0.065, "animal": 0.334}),
             "superquadric": ("Paschalidou 2019", {"chair": 0.141, "airplane": 0.181, "animal": 0.751})}
# A supervised parser's handle family -> the unsupervised family it is set beside: cuboids against
# cuboids (one primitive, only the supervision differs); sphere-meshes against superquadrics, the
# pairing of the paper's Table 1 (its sphere-mesh row beside Paschalidou's superquadrics).
PAIRS = {"cuboid": "cuboid", "sphere_triangle": "superquadric"}
MARK = "<!-- table1-baselines "


@dataclass(frozen=True)
class Method:
    """One ``--method LABEL=KIND:WHAT``."""

    label: str
    source: str
    what: str


@dataclass(frozen=True)
class Row:
    """One line of the table: a method's (or its refinement's) mean scores over the meshes."""

    label: str
    family: str  # the handle type
    role: str  # supervised | unsupervised | fit
    refined: bool
    scores: dict[str, float]
    reported: tuple[float, str] | None = None  # (IoU, whose) as reported for this category and kind

    def reported_text(self) -> str:
        return f"{self.reported[0]:.3f} ({self.reported[1]})" if self.reported else ""


def parse_method(text: str) -> Method:
    """``LABEL=KIND:WHAT`` as a :class:`Method`, or one clear line."""
    label, eq, spec = text.partition("=")
    source, colon, what = spec.partition(":")
    if not (eq and colon and label.strip() and what.strip()):
        raise SystemExit(f"--method {text!r}: expected LABEL=KIND:WHAT, e.g. 'fit superquadric=fit:superquadric'")
    if source not in SOURCES:
        raise SystemExit(f"--method {text!r}: unknown kind {source!r} (one of {', '.join(SOURCES)})")
    return Method(label.strip(), source, what.strip())


# --- running the methods -----------------------------------------------------------------


class Parser:
    """A learned parser, run as ``shapehandles parse --up U [--refine]`` runs it."""

    def __init__(self, method: Method, up: str, refine_steps: int | None):
        from shapehandles.inference import load_checkpoint

        self.method, self.up, self.refine_steps = method, up, refine_steps
        try:
            self.model = load_checkpoint(self._weights(method), device="cpu")
        except ShapeHandlesError as e:
            raise SystemExit(f"--method {method.label!r}: {e}") from None
        if self.model.kind != "parser":
            raise SystemExit(f"--method {method.label!r}: {self.model.path} is a {self.model.kind}, not a parser")
        self.family = self.model.handle_type.name
        self.role = "unsupervised" if self.model.preset.startswith("unsupervised") else "supervised"

    @staticmethod
    def _weights(method: Method) -> Path:
        if method.source == "checkpoint":
            if not Path(method.what).exists():
                raise SystemExit(f"--method {method.label!r}: checkpoint not found: {method.what}")
            return Path(method.what)
        from shapehandles.pretrained import shipped

        models = {m.name: m for m in shipped()}
        if method.what not in models:
            raise SystemExit(f"--method {method.label!r}: no shipped model {method.what!r} (shipped: {', '.join(models)})")
        return models[method.what].weights

    def rows(self) -> list[tuple[str, bool]]:
        return [(self.method.label, False)] + ([(f"{self.method.label} + refine", True)] if self.refine_steps else [])

    def run(self, record: Path, mesh: Path) -> list[tuple[HandleSet, float]]:
        """The parse (and its refinement) in the mesh's frame, each with its seconds."""
        from shapehandles.apps.parse import parse_surface
        from shapehandles.apps.refine import RefineSettings
        from shapehandles.data.points import read_points

        t0 = time.perf_counter()
        points = read_points(mesh, num_samples=10_000, seed=0)
        q = turned(points, record, self.up)
        settings = RefineSettings(steps=self.refine_steps, seed=0) if self.refine_steps else None
        parsed = parse_surface(self.model, points, q, seed=0, refine=settings)
        t_parse = time.perf_counter() - t0 - parsed.seconds.get("refine", 0.0)
        out = [(parsed.handles, t_parse)]
        if parsed.refined is not None:
            out.append((parsed.refined, t_parse + parsed.seconds["refine"]))
        return out


class Fit:
    """The training-free fit, as ``shapehandles fit MESH --handles KIND`` runs it."""

    role = "fit"

    def __init__(self, method: Method, max_handles: int):
        from shapehandles.fitting.pipeline import KINDS

        if method.what not in KINDS:
            raise SystemExit(f"--method {method.label!r}: the fit takes {' or '.join(KINDS)}, not {method.what!r}")
        self.method, self.family, self.max_handles = method, method.what, max_handles

    def rows(self) -> list[tuple[str, bool]]:
        return [(self.method.label, False)]

    def run(self, record: Path, mesh: Path) -> list[tuple[HandleSet, float]]:
        from shapehandles.data.meshes import load_mesh
        from shapehandles.fitting.pipeline import FitConfig, fit_mesh

        t0 = time.perf_counter()
        m = load_mesh(mesh)
        params, _ = fit_mesh(m.vertices, m.faces, self.family, FitConfig(max_handles=self.max_handles))
        return [(HandleSet(self.family, params, frame=m.frame), time.perf_counter() - t0)]


def build(method: Method, up: str, refine_steps: int | None, max_handles: int) -> Parser | Fit:
    return Fit(method, max_handles) if method.source == "fit" else Parser(method, up, refine_steps)


def reported(category: str, role: str, family: str) -> tuple[float, str] | None:
    """The IoU printed for this category and kind of method, and whose it is (None where none)."""
    if role == "supervised" and (category, family) in PAPER:
        return PAPER[(category, family)], "the paper"
    who, numbers = BASELINES.get(family, ("", {}))
    return (numbers[category], who) if role == "unsupervised" and category in numbers else None


def run_table(category: str, shapes, methods: list[Parser | Fit], work: Path) -> tuple[list[Row], list[str]]:
    """Every method on every ``(stem, record, mesh)``: its rows' mean scores (handle files under
    ``work``) and the stems left out because protocol v1 cannot score their mesh (no inside)."""
    from shapehandles.data.meshes import load_mesh
    from shapehandles.eval.evaluator import evaluate_pair, gt_occupancy
    from shapehandles.eval.shapes import Shape

    scores: dict[str, list[dict]] = {label: [] for m in methods for label, _ in m.rows()}
    unscorable = []
    for stem, record, mesh in shapes:
        gt = Shape(mesh, mesh=load_mesh(mesh))
        try:
            gt_occupancy(gt)
        except ShapeHandlesError as e:
            print(f"{stem:>12s}  left out: {e}", flush=True)
            unscorable.append(stem)
            continue
        for m in methods:
            for (label, _), (hs, seconds) in zip(m.rows(), m.run(record, mesh)):
                save_handles(hs, work / slug(label) / f"{stem}.json")
                row = {**evaluate_pair(hs, gt), "seconds": seconds}
                scores[label].append(row)
                print(f"{stem:>12s}  {label:32s} IoU {row['iou']:.3f}  voxel {row['voxel_iou']:.3f}  "
                      f"CD-L1 {row['chamfer_l1']:.4f}  F {row['fscore']:.3f}  {row['handles']:2d} handles  "
                      f"{seconds:5.2f} s", flush=True)
    rows = [Row(label, m.family, m.role, refined, {k: statistics.mean(r[k] for r in scores[label]) for k in METRICS},
                None if refined else reported(category, m.role, m.family))
            for m in methods for label, refined in m.rows()]
    return rows, unscorable


def slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


# --- the results file --------------------------------------------------------------------


def ratios(category: str, rows: list[Row]) -> list[str]:
    """Supervised / unsupervised IoU for every pair of the same family (PAIRS), parse with parse and
    refined with refined, beside the ratio of the numbers reported for that pair."""
    out = []
    for s in rows:
        for u in rows:
            if (s.role, u.role) == ("supervised", "unsupervised") and PAIRS.get(s.family) == u.family \
                    and s.refined == u.refined:
                a, b = reported(category, s.role, s.family), reported(category, u.role, u.family)
                theirs = (f"as reported: {a[0]:.3f} / {b[0]:.3f} = {a[0] / b[0]:.2f}x" if a and b
                          else "no reported pair for this category")
                out.append(f"- {s.label} / {u.label}: {s.scores['iou']:.3f} / {u.scores['iou']:.3f} = "
                           f"**{s.scores['iou'] / max(u.scores['iou'], 1e-9):.2f}x** ({theirs}; the paper claims ~2x)")
    return out


def section(category: str, command: str, meta: dict, rows: list[Row]) -> str:
    """The category's section: how it was run, the table, the ratios, and its rows as JSON for the summary."""
    lines = [f"## {category}", "",
             f"`{command}`", "",
             f"{meta['n']} held-out meshes ({meta['split']}) of {meta['data']} (records' categories: "
             f"{meta['categories']}), parsers turned with --up {meta['up']}. {meta['machine']}, load average "
             f"{meta['load'][0]:.1f} at the start, {meta['load'][1]:.1f} at the end (shared with other jobs). "
             "Protocol v1 against the meshes (`evaluate_pair`, as `shapehandles evaluate`); Chamfer-L1 in the "
             "canonical frame (radius 1). *As reported*: the paper's or the baseline paper's own number for this "
             "category and kind of method, on their data and protocol, not comparable cell for cell with ours."
             + (f" Left out, because protocol v1 cannot score a mesh without an inside: {', '.join(meta['unscorable'])}."
                if meta.get("unscorable") else ""), "",
             "| method | IoU | voxel IoU | Chamfer-L1 | F-score@0.02 | handles | s / shape | as reported (their data, protocol) |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        s = r.scores
        lines.append(f"| {r.label} | {s['iou']:.3f} | {s['voxel_iou']:.3f} | {s['chamfer_l1']:.4f} | {s['fscore']:.3f} "
                     f"| {s['handles']:.1f} | {s['seconds']:.2f} | {r.reported_text()} |")
    pairs = ratios(category, rows)
    lines += ["", "Supervised / unsupervised IoU, pairs of one handle family: supervised cuboids with unsupervised "
              "cuboids (one primitive, only the supervision differs), supervised sphere-meshes with unsupervised "
              "superquadrics (the paper's Table 1 sets its sphere-mesh row beside Paschalidou 2019's superquadrics).",
              ""] + (pairs or ["- none yet: no supervised and unsupervised parser of a paired family in this run."])
    lines += ["", MARK + json.dumps({"category": category, "n": meta["n"], "rows": [asdict(r) for r in rows]}) + " -->"]
    return "\n".join(lines)


def summary(sections: dict[str, str]) -> list[str]:
    """IoU per method (rows) and category (columns), from the sections' JSON."""
    data = {c: json.loads(re.search(re.escape(MARK) + r"(.*) -->", text).group(1)) for c, text in sections.items()}
    cats = [c for c in CATEGORIES if c in data]
    labels = list(dict.fromkeys(r["label"] for c in cats for r in data[c]["rows"]))
    cell = {(c, r["label"]): r for c in cats for r in data[c]["rows"]}
    lines = ["## Summary: IoU (protocol v1), held-out meshes", "",
             "[bracketed]: the number reported for that category and kind of method, on their data and protocol.", "",
             "| method | " + " | ".join(cats) + " |", "|---|" + "---:|" * len(cats),
             "| held-out meshes | " + " | ".join(str(data[c]["n"]) for c in cats) + " |"]
    for label in labels:
        cells = []
        for c in cats:
            r = cell.get((c, label))
            rep = f" [{r['reported'][0]:.3f}]" if r and r["reported"] else ""
            cells.append(f"{r['scores']['iou']:.3f}{rep}" if r else "")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def write_section(out: Path, category: str, text: str) -> None:
    """Put ``text`` in place of ``category``'s section of ``out`` and rewrite the summary above them."""
    old = out.read_text() if out.exists() else ""
    sections = {m.group(1): m.group(0).rstrip("\n") for m in re.finditer(r"^## (\w+)\n.*?(?=^## |\Z)", old, re.S | re.M)
                if m.group(1) in CATEGORIES}
    sections[category] = text
    sections = {c: sections[c] for c in CATEGORIES if c in sections}
    head = ["# Table 1 with its baselines: supervised parsers, unsupervised parsers and the direct fit", "",
            "Written by `benchmarks/exp_table1_baselines.py`: every method on the same held-out real meshes, "
            "scored by one protocol; one section per category (a rerun replaces its section).", ""]
    atomic.write_text(out, "\n".join(head + summary(sections) + [""] + ["\n\n".join(sections.values()), ""]))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True, choices=CATEGORIES, help="the section, and the reported numbers shown")
    ap.add_argument("--data", type=Path, nargs="+", required=True, help="one or more prepared datasets, pooled")
    ap.add_argument("--method", action="append", required=True, type=parse_method, metavar="LABEL=KIND:WHAT",
                    help=f"KIND: {', '.join(SOURCES)}; repeat for every row")
    ap.add_argument("--split", default="test", choices=SPLITS)
    ap.add_argument("--up", default="record", choices=("record", *UP_CHOICES),
                    help="how each mesh is turned before parsing: as its record was prepared, or parse's --up")
    ap.add_argument("--refine", action="store_true", help="a '+ refine' row for every parser (parse --refine)")
    ap.add_argument("--max-handles", type=int, default=16, help="the fit's K")
    ap.add_argument("--limit", type=int, default=None, help="the first N meshes")
    ap.add_argument("--work", type=Path, default=Path("/tmp/table1_baselines"), help="the handle files, per method")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    from shapehandles.apps.refine import RefineSettings

    if len({m.label for m in args.method}) < len(args.method):
        raise SystemExit("--method: two methods share a label")
    if args.max_handles < 1 or (args.limit is not None and args.limit < 1):
        raise SystemExit("--max-handles and --limit must be at least 1")
    shapes = pooled(args.data, args.split)[: args.limit]
    steps = RefineSettings().steps if args.refine else None
    methods = [build(m, args.up, steps, args.max_handles) for m in args.method]
    load0 = os.getloadavg()[0]
    rows, unscorable = run_table(args.category, shapes, methods, args.work)
    if len(unscorable) == len(shapes):
        raise SystemExit("protocol v1 can score none of the held-out meshes (each has no inside)")
    meta = {"n": len(shapes) - len(unscorable), "unscorable": unscorable, "split": args.split, "up": args.up, "machine": machine(),
            "load": (load0, os.getloadavg()[0]), "data": " + ".join(f"`{d.name}`" for d in args.data),
            "categories": "/".join(sorted({str(load_handles(f).meta.get("category", "?")) for _, f, _ in shapes}))}
    command = shlex.join([".venv/bin/python", "benchmarks/exp_table1_baselines.py", *(sys.argv[1:] if argv is None else argv)])
    text = section(args.category, command, meta, rows)
    write_section(args.out, args.category, text)
    print(text)


if __name__ == "__main__":
    main()
