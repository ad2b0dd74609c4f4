"""``evaluate-samples``' work: the reference set, both sides' point clouds, the metrics, the code
spectrum, and the report files (``metrics.json``, ``report.md``, ``spectrum.png``, ``samples.png``).

Both sides are treated alike: the N samples of the VAE and the held-out shapes of a prepared
dataset's split are handle sets, and each becomes ``points`` samples on the boundary of the union
of its existing handles (:func:`shapehandles.eval.surface.sample_handles_surface`), seeded per
(seed, side, index). A sample with no surface (no existing handle, or only degenerate ones) is
kept as an empty cloud, the worst sample the metrics know (:mod:`shapehandles.eval.sample_metrics`).
The code spectrum compares the covariance of the training split's codes (the encoder's mean
codes) with the covariance of the prior that sampling draws from.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.eval import sample_metrics as sm
from shapehandles.eval.surface import sample_handles_surface
from shapehandles.handle_file import HandleSet

ENCODE_BATCH = 256
SHOWN = 8  # samples and references in samples.png


@dataclass
class SampleEvaluation:
    """The metrics line and what the report files draw."""

    metrics: dict[str, Any]
    samples: list[HandleSet]
    references: list[HandleSet]
    code_eigenvalues: np.ndarray
    prior_eigenvalues: np.ndarray


def progress(items: Iterable, desc: str) -> Iterable:
    """``items`` with a tqdm bar on stderr, shown only on a terminal."""
    from tqdm import tqdm

    return tqdm(items, desc=desc, file=sys.stderr, leave=False, disable=None)


def split_sets(root: str | Path, split: str, handle_type: str) -> list[HandleSet]:
    """The handle sets (existing handles) of a prepared dataset's split, checked against the model's type."""
    from shapehandles.data.handle_dataset import HandleDataset

    ds = HandleDataset(root, split)
    if ds.handle_type != handle_type:
        raise ShapeHandlesError(f"{root} holds {ds.handle_type} handles but the model generates {handle_type} handles")
    return [HandleSet(ds.handle_type, r["params"].double().numpy(), meta={"id": r["id"], "category": r["category"]})
            for r in ds.records]


def _surface_seed(seed: int, side: int, k: int) -> int:
    return int(np.random.SeedSequence([seed, side, k]).generate_state(1)[0])


def surface_clouds(sets: Sequence[HandleSet], points: int, seed: int, side: int, desc: str) -> list[np.ndarray]:
    """``points`` surface samples of each set (seeded by ``(seed, side, index)``); ``(0, 3)`` for a
    set with no surface (no existing handle, or only degenerate ones)."""
    out = []
    for k, hs in enumerate(progress(sets, desc)):
        try:
            out.append(sample_handles_surface(hs, points, _surface_seed(seed, side, k)))
        except ShapeHandlesError:  # no area: as empty as a set without handles
            out.append(np.zeros((0, 3)))
    return out


def training_codes(model: Any, sets: Sequence[HandleSet]) -> np.ndarray:
    """``(n, Z)`` codes of ``sets``, encoded in batches of :data:`ENCODE_BATCH`."""
    from shapehandles.apps.latent import encode

    starts = range(0, len(sets), ENCODE_BATCH)
    return np.concatenate([encode(model, sets[s:s + ENCODE_BATCH]).cpu().double().numpy()
                           for s in progress(starts, "encode train split")])


def evaluate(
    model: Any, reference: str | Path, n: int | None, split: str, points: int, seed: int, prior: str = "auto"
) -> SampleEvaluation:
    """Sample the VAE from ``prior`` (see :func:`shapehandles.apps.sample`), score the samples against
    the split's shapes and compare the code spectra."""
    from shapehandles.apps import sample
    from shapehandles.apps.latent import type_name

    start = time.perf_counter()
    refs = split_sets(reference, split, type_name(model))
    if len(refs) < 2:
        raise ShapeHandlesError(f"{reference}: split {split!r} has {len(refs)} shape; the metrics need at least 2")
    train = split_sets(reference, "train", type_name(model))
    if len(train) < 2:
        raise ShapeHandlesError(f"{reference}: the code spectrum needs at least 2 shapes in split 'train', "
                                f"found {len(train)}")
    samples = sample(model, len(refs) if n is None else n, seed=seed, prior=prior)
    ref_clouds = surface_clouds(refs, points, seed, 1, "reference surfaces")
    bare = [r.meta["id"] for r, c in zip(refs, ref_clouds) if len(c) == 0]
    if bare:
        raise ShapeHandlesError(f"{reference}: reference shape {bare[0]} has no surface (no existing, non-degenerate handle)")
    clouds = surface_clouds(samples, points, seed, 0, "sample surfaces") + ref_clouds
    pairs = len(clouds) * (len(clouds) - 1) // 2
    d = sm.chamfer_matrix(clouds, progress=lambda it: progress(it, f"Chamfer distances ({pairs} pairs)"))
    s = len(samples)
    scores = sm.sample_scores(d[:s, :s], d[s:, s:], d[:s, s:])
    code_ev = sm.code_spectrum(training_codes(model, train))
    prior_ev = sm.spectrum(model.prior_covariance(prior))
    metrics = {
        **{k: (v if np.isfinite(v) else None) for k, v in scores.items()},  # MMD is inf when no sample has a surface
        "n_samples": s,
        "n_reference": len(refs),
        "empty_samples": sum(len(c) == 0 for c in clouds[:s]),
        "points": points,
        "seed": seed,
        "split": split,
        "prior": samples[0].meta["prior"],
        "spectrum": {"train_codes": len(train), "codes": sm.spectrum_summary(code_ev),
                     "prior": sm.spectrum_summary(prior_ev)},
        "seconds": round(time.perf_counter() - start, 2),
    }
    return SampleEvaluation(metrics, samples, refs, code_ev, prior_ev)


def write_report(out: Path, ev: SampleEvaluation, sources: dict[str, Any]) -> None:
    """``metrics.json``, ``report.md``, ``spectrum.png`` and ``samples.png`` in ``out`` (a staging folder)."""
    from shapehandles.apps.outputs import write_figure, write_metrics
    from shapehandles.viz.gallery import handles_grid

    write_metrics(out, {**sources, **ev.metrics})
    atomic.write_text(out / "report.md", report_text(ev.metrics, sources))
    write_figure(out / "spectrum.png", spectrum_plot(ev.code_eigenvalues, ev.prior_eigenvalues))
    shown = ev.samples[:SHOWN] + ev.references[:SHOWN]
    caps = [f"sample {k} ({h.num_existing})" for k, h in enumerate(ev.samples[:SHOWN])]
    caps += [f"{h.meta.get('id', k)} ({h.num_existing})" for k, h in enumerate(ev.references[:SHOWN])]
    cols = max(min(SHOWN, len(ev.samples)), min(SHOWN, len(ev.references)))
    image = handles_grid(shown, caps, cols=cols, cell=(192, 192), title="samples (top) and references (bottom)")
    write_figure(out / "samples.png", image)


def report_text(m: dict[str, Any], sources: dict[str, Any]) -> str:
    """The human summary: the metrics, how to read them, and the spectra side by side."""
    def num(v: Any) -> str:
        return "n/a" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)

    codes, prior = m["spectrum"]["codes"], m["spectrum"]["prior"]
    rows = [f"| {k} | {num(codes[k])} | {num(prior[k])} |" for k in codes]
    return "\n".join([
        "# Sample quality",
        "",
        f"{m['n_samples']} samples of `{sources['checkpoint']}` (seed {m['seed']}) against the {m['n_reference']} "
        f"shapes of split `{m['split']}` of `{sources['reference']}`, {m['points']} points on each union surface.",
        "",
        "| metric | value | ideal |",
        "|---|---|---|",
        f"| 1-NNA-CD | {num(m['nna_cd'])} | 0.5 (1.0: every sample told apart; below 0.5: copies) |",
        f"| COV-CD | {num(m['cov_cd'])} | high (fraction of references nearest to some sample) |",
        f"| MMD-CD | {num(m['mmd_cd'])} | low (mean CD from a reference to its nearest sample) |",
        f"| samples with no surface | {m['empty_samples']} | 0 (counted as the worst possible sample) |",
        "",
        "CD is PointFlow's squared Chamfer distance: mean_x min_y |x-y|^2 + mean_y min_x |x-y|^2, in the canonical",
        "frame. 1-NNA is the leave-one-out 1-nearest-neighbour accuracy on samples ∪ references.",
        "",
        f"## Code spectrum ({m['spectrum']['train_codes']} training codes against the prior; `spectrum.png`)",
        "",
        "| | training codes | prior |",
        "|---|---|---|",
        *rows,
        "",
        "Samples land where the decoder was trained when the two columns agree; a prior with far more",
        "variance (trace / dim) or far more effective dimensions than the codes draws codes the decoder never saw.",
        "",
        f"Took {m['seconds']} s.",
        "",
    ])


def spectrum_plot(codes: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 picture of both eigenvalue sequences (descending) on a log scale;
    numerically zero ones (below 1e-12 of the largest) are not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for ev, label in ((codes, "training codes"), (prior, "prior")):
        k, shown = np.arange(1, len(ev) + 1), ev > 1e-12 * ev.max(initial=0.0)
        ax.plot(k[shown], ev[shown], label=label, lw=1.4)
    ax.set_yscale("log")
    ax.set_xlabel("eigenvalue index (descending)")
    ax.set_ylabel("variance")
    ax.set_title("covariance spectrum: training codes vs prior")
    ax.legend(loc="lower left")
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image
