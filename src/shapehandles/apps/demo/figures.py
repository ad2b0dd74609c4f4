"""The demo's pictures: the paper's Figures 1, 7, 8, 9 from the VAE, parses, sphere-meshes, the shipped parsers.

Each application's sets and picture are written by :func:`shapehandles.apps.outputs.write_app`,
as its command writes them; the pictures go to ``OUTPUT/figures``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from shapehandles import atomic
from shapehandles.handle_file import HandleSet, load_handles, save_handles


def app_figures(vae: Any, tests: list[HandleSet], out: Path, seed: int) -> dict[str, Path]:
    """Sample, interpolate, complete and edit with ``vae``; returns the figures by caption."""
    from shapehandles import apps
    from shapehandles.apps.outputs import write_app, write_figure, write_set
    from shapehandles.viz import gallery

    fig = atomic.ensure_writable_dir(out / "figures")
    samples = apps.sample(vae, 16, seed)
    write_app(out / "samples", samples, "sample", fig / "samples.png",
              gallery.handles_grid(samples, cols=4, title=f"random samples z ~ {_prior_text(vae)}"))

    a, b = _two_different(tests)
    path = apps.interpolate(vae, a, b, steps=8)
    write_app(out / "interpolation", path, "step", fig / "interpolation.png",
              gallery.interpolation_strip(path, title=f"{a.meta.get('id')} -> {b.meta.get('id')}"))

    base = a.existing()
    keep = np.argsort(-np.prod(base.params[:, 3:6], axis=1))[:2]
    partial = HandleSet(base.type, base.params[keep], None, None, {"id": f"{a.meta.get('id')}_partial"})
    save_handles(partial, out / "completion" / "partial.json")
    props = apps.complete(vae, partial, proposals=3)
    write_app(out / "completion", props, "proposal", fig / "completion.png", gallery.completion_figure(
        partial, props, highlights=[p.meta.get("matches", []) for p in props],
        captions=[f"proposal {k + 1}: {p.meta['existing']} handles" for k, p in enumerate(props)],
        title="completion from the two largest handles"))

    edited, changed = _stretch_largest(base)
    save_handles(base, out / "editing" / "original.json")
    save_handles(edited, out / "editing" / "edited.json")
    result = apps.edit(vae, base, edited)
    write_set(out / "editing", result, "result")  # named like the edit command's output
    write_figure(fig / "editing.png", gallery.editing_figure(
        base, edited, result, edited_indices=changed, result_highlight=result.meta.get("matches", []),
        title="edit: the largest handle stretched 40%"))
    return {"sample gallery (paper Fig. 1)": fig / "samples.png",
            "interpolation strip (Fig. 7)": fig / "interpolation.png",
            "completion figure (Fig. 8)": fig / "completion.png",
            "editing figure (Fig. 9)": fig / "editing.png"}


def data_figures(parser_dir: Path, gt_dir: Path, sph: Path, out: Path) -> dict[str, Path]:
    """Parses beside their meshes and the sphere-mesh supervision (each only when there is one)."""
    from shapehandles.apps.outputs import write_figure
    from shapehandles.data.meshes import load_mesh
    from shapehandles.viz import gallery
    from shapehandles.viz.render import render_handles, render_mesh

    fig = atomic.ensure_writable_dir(out / "figures")
    written: dict[str, Path] = {}
    imgs, caps = [], []
    for p in _one_per_category(sorted(parser_dir.glob("*.json")), 4):
        hs = load_handles(p)
        mesh = load_mesh(gt_dir / f"{p.stem}.obj")
        imgs += [render_mesh(mesh.vertices, mesh.faces, (256, 256)), render_handles(hs, (256, 256))]
        caps += [f"{hs.meta.get('category', p.stem)}: mesh", f"parse: {hs.num_existing} cuboids"]
    if imgs:
        written["parses beside their meshes"] = write_figure(fig / "parses.png", gallery.grid(
            imgs, caps, cols=4, title="shape parsing from 1024-point clouds (held-out shapes)"))
    imgs, caps = [], []
    for p in sorted((sph / "shapes").glob("*.json"))[:4]:
        hs = load_handles(p)
        pts = np.load(p.with_suffix("").with_suffix(".points.npy"))
        imgs += [render_handles(hs, (256, 256), points=None), render_handles(hs, (256, 256), points=pts)]
        caps += [f"{hs.meta.get('num_spheres', '?')} spheres", "with the surface points"]
    if imgs:
        written["sphere-mesh supervision"] = write_figure(
            fig / "sphere_meshes.png", gallery.grid(imgs, caps, cols=4, title="adaptive sphere-meshes (SQEM)"))
    return written


def shipped_figure(rows: list[dict[str, Any]], title: str, out: Path) -> dict[str, Path]:
    """One row per mesh: the mesh, then each shipped model's parse and refined parse with their IoUs."""
    from shapehandles.apps.outputs import write_figure
    from shapehandles.viz import gallery

    by_mesh: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_mesh.setdefault(r["mesh"], []).append(r)
    if not by_mesh:
        return {}
    cols = 1 + 2 * max(len(mine) for mine in by_mesh.values())
    imgs, caps = [], []
    for mine in by_mesh.values():
        row_imgs, row_caps = _shipped_row(mine)
        blank = cols - len(row_imgs)  # a category with fewer shipped models than another
        imgs += row_imgs + [np.full_like(row_imgs[0], 255)] * blank
        caps += row_caps + [""] * blank
    return {"shipped parsers' parses": write_figure(atomic.ensure_writable_dir(out / "figures") / "shipped_parses.png",
                                                    gallery.grid(imgs, caps, cols=cols, title=title))}


def _shipped_row(rows: list[dict[str, Any]]) -> tuple[list[np.ndarray], list[str]]:
    """The pictures and captions of one mesh's row: the mesh, then each model's parse and refined parse."""
    from shapehandles.data.meshes import load_mesh
    from shapehandles.eval.shapes import in_frame_of
    from shapehandles.viz.render import render_handles, render_mesh

    mesh = load_mesh(rows[0]["mesh"], rows[0]["up"])
    imgs = [render_mesh(mesh.vertices, mesh.faces, (256, 256))]
    caps = [f"{Path(rows[0]['mesh']).stem}: {'real' if rows[0]['real'] else 'procedural'} mesh"]
    for r in rows:
        for name, label in (("parse", r["model"]), ("refined", f"refined, {r['refine_steps']} steps")):
            hs = in_frame_of(load_handles(r[name]["file"]), mesh.frame, name)  # drawn where the mesh is
            imgs.append(render_handles(hs, (256, 256)))
            caps.append(f"{label}: IoU {r[name]['iou']:.3f}")
    return imgs, caps


def overview_figure(pics: dict[str, Path], out: Path) -> dict[str, Path]:
    """The README's picture: the sample gallery on the left; the edit, the parses, the sphere-meshes
    and the shipped parsers' parses stacked on the right (each scaled to the column's width; missing ones left out)."""
    from PIL import Image

    from shapehandles.apps.outputs import write_figure

    names = ("editing.png", "parses.png", "sphere_meshes.png", "shipped_parses.png")
    right = [Image.open(p).convert("RGB") for p in pics.values() if p.name in names]
    left = [Image.open(p).convert("RGB") for p in pics.values() if p.name == "samples.png"]
    if not left or not right:
        return {}
    width = max(im.width for im in right)
    right = [im.resize((width, round(im.height * width / im.width))) for im in right]
    height = sum(im.height for im in right)
    gallery = left[0].resize((round(left[0].width * height / left[0].height), height))
    canvas = Image.new("RGB", (gallery.width + width, height), "white")
    canvas.paste(gallery, (0, 0))
    y = 0
    for im in right:
        canvas.paste(im, (gallery.width, y))
        y += im.height
    return {"overview (the README's picture)": write_figure(out / "figures" / "overview.png", np.asarray(canvas))}


def _one_per_category(paths: list[Path], n: int) -> list[Path]:
    """Up to ``n`` files, one per category first (ids look like ``procedural_<category>_<k>``)."""
    seen, first, rest = set(), [], []
    for p in paths:
        cat = load_handles(p).meta.get("category")
        (rest if cat in seen else first).append(p)
        seen.add(cat)
    return (first + rest)[:n]


def _prior_text(vae: Any) -> str:
    return "the fitted prior" if getattr(vae, "prior_name", "standard") == "fitted" else "N(0, I)"


def _two_different(sets: list[HandleSet]) -> tuple[HandleSet, HandleSet]:
    a = sets[0]
    b = next((s for s in sets[1:] if s.meta.get("category") != a.meta.get("category")), sets[-1])
    return a, b


def _stretch_largest(hs: HandleSet) -> tuple[HandleSet, list[int]]:
    """The user's edit in the editing figure: the largest cuboid 40% longer along its longest axis."""
    i = int(np.argmax(np.prod(hs.params[:, 3:6], axis=1)))
    p = hs.params.copy()
    k = 3 + int(np.argmax(p[i, 3:6]))
    p[i, k] *= 1.4
    return HandleSet(hs.type, p, hs.existence.copy(), hs.frame, {**hs.meta, "edited": True}), [i]
