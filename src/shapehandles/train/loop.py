"""The training loop: alternating (paper default) or joint schedule, checkpoints and resume.

Alternating (Sec. 3.2): stage ``params`` trains the encoder and ``g_p`` on the coverage ``C``
with ``g_e`` frozen at its all-ones start; stage ``existence`` freezes encoder and ``g_p`` and
trains ``g_e`` on ``L_rec = P + C`` (frozen = its parameters are not updated). Joint: everything on
``L_rec`` for ``2 x iterations``. The VAE adds ``lambda L_reg`` and feeds the decoder the noisy
code ``Q(x) + delta`` in training. Each stage has its own Adam optimizer (lr 1e-3).

Everything random is a pure function of the seed and the global step (batches, point subsets,
the VAE's noise), and the model's initial weights of the seed, so a resumed run is
bit-identical to an uninterrupted one on the same machine.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch
import torch.distributed

from shapehandles import atomic, losses
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import EXISTS
from shapehandles.handles import get_handle_type
from shapehandles.kernels.similarity import probe_grid
from shapehandles.models import HandleModel, build_model
from shapehandles.train import checkpoint as ckpt_io
from shapehandles.train import metrics, precision
from shapehandles.train.config import TrainConfig
from shapehandles.train.data import ShapeDataset, ShapeStream, open_dataset, seed_of, type_name
from shapehandles.train.distributed import DistContext, setup
from shapehandles.unsupervised_losses import unsupervised_terms

LOSS_CURVE = "loss_curve.png"


def set_stage(model: HandleModel, stage: str) -> list[torch.nn.Parameter]:
    """Freeze the parts ``stage`` does not train (``requires_grad``); returns the trained parameters.

    Frozen parts stay in train mode, as in the stage before: their batch norm keeps normalising
    with batch statistics, so freezing changes no output (eval-mode statistics would, by the
    unbiased-variance factor ``B / (B - 1)`` alone).
    """
    groups = model.parameter_groups()
    trained = list(groups) if stage == "joint" else [stage]
    model.train()
    for name, params in groups.items():
        for p in params:
            p.requires_grad_(name in trained)
    return [p for name in trained for p in groups[name]]


def batch_inputs(model: HandleModel, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor | None]:
    if model.kind == "parser":
        return batch["points"], None
    return batch["params"], batch["mask"]


class Trainer:
    """One process's part of a run. ``fit()`` trains to the end (resuming if asked)."""

    def __init__(
        self,
        config: TrainConfig,
        dataset: ShapeDataset,
        ctx: DistContext | None = None,
        resume: bool = False,
        progress: bool = True,
    ):
        self.config = config.validate()
        if config.out is None:
            raise ShapeHandlesError("no run folder given: pass -o RUN_DIR")
        if config.loss.objective == "supervised" and type_name(dataset) != config.model.handle_type:
            raise ShapeHandlesError(
                f"dataset holds {type_name(dataset)} handles but the config trains {config.model.handle_type}"
            )
        self.ctx = ctx or DistContext()
        self.device = self.ctx.device
        self.out = Path(config.out)
        self.ckpt_path = self.out / ckpt_io.FILENAME
        self.metrics_path = self.out / "metrics.jsonl"
        self.progress = progress and self.ctx.is_main
        self.handle_type = get_handle_type(config.model.handle_type)
        self.model = build_model(config.model, config.seed).to(self.device)
        large = config.model.kind == "parser"
        self.autocast_dtype = precision.resolve(config.precision, self.device, large_inputs=large)
        self.probes = probe_grid(config.loss.probes_per_axis, device=self.device)
        self.stream = ShapeStream(
            dataset, config.optim.batch_size, config.seed, config.model.num_points, self.ctx.rank, self.ctx.world,
            config.augment_rotate, config.augment_mirror,
        )
        self.state = ckpt_io.TrainState()
        self._resume_ckpt: ckpt_io.Checkpoint | None = None
        self._started, self._bar, self._t0 = False, None, 0.0
        self._last_opt: torch.optim.Optimizer | None = None  # the final checkpoint keeps its state
        if resume:
            self._load_for_resume()
        elif config.init is not None:
            ckpt_io.load_init(self.model, config)

    # --- checkpoints ------------------------------------------------------------------

    def _load_for_resume(self) -> None:
        if not self.ckpt_path.exists():
            raise ShapeHandlesError(f"--resume: no checkpoint in {self.out} (expected {self.ckpt_path.name})")
        ck = ckpt_io.load(self.ckpt_path)
        ckpt_io.check_compatible(ck, self.config)
        ckpt_io.load_model_state(self.model, ck)
        self.state = ck.state
        self._resume_ckpt = ck

    def _save(self, opt: torch.optim.Optimizer) -> None:
        if self.ctx.is_main:
            ckpt_io.save(self.ckpt_path, self.config, self.state, self.model, opt)

    # --- one step ---------------------------------------------------------------------

    def _forward(self, net: torch.nn.Module, batch: dict[str, Any], step: int) -> dict[str, torch.Tensor]:
        cfg = self.config
        x, mask = batch_inputs(self.model, batch)
        if mask is not None and not bool(mask.any(dim=1).all()):
            empty = [i for i, m in zip(batch["ids"], mask.any(dim=1).tolist()) if not m]
            raise ShapeHandlesError(f"shape {empty[0]} has no handles: an auto-encoder cannot encode an empty set")
        noise_gen = None
        noise = None
        if cfg.model.kind == "vae":
            noise_gen = torch.Generator(device=self.device).manual_seed(seed_of(cfg.seed, step, self.ctx.rank, 2))
            shape = (x.shape[0], cfg.model.latent_dim)
            noise = torch.randn(shape, generator=noise_gen, device=self.device) * cfg.loss.vae_c**0.5
        with precision.autocast(self.device, self.autocast_dtype):
            z, params, existence = net(x, mask, noise)
        z = z.float()  # the regulariser and the set losses run in fp32
        if cfg.loss.objective == "unsupervised":  # the shape's points alone; its handles are ignored
            gen = torch.Generator(device=self.device).manual_seed(seed_of(cfg.seed, step, self.ctx.rank, 3))
            return unsupervised_terms(
                batch["points"], params, existence, self.handle_type, cfg.loss.samples_per_face, cfg.loss.parsimony, gen
            )
        p, c = losses.reconstruction_terms(
            params, existence, batch["params"], self.handle_type, self.probes, batch["mask"], cfg.loss.similarity,
            backend=cfg.loss.backend, reading=cfg.loss.coverage,
        )
        terms = {"coverage": c, "precision": p}
        if cfg.model.kind == "vae":
            terms["regulariser"] = losses.vae_regulariser(
                z, cfg.loss.vae_c, generator=noise_gen, form=cfg.loss.vae_regulariser
            )
        return terms

    def _loss(self, stage: str, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.config.loss.objective == "unsupervised":  # all three terms in every stage (docs/training.md)
            return sum(terms.values())
        rec = terms["coverage"] if stage == "params" else terms["coverage"] + terms["precision"]
        if "regulariser" in terms:
            rec = rec + self.config.loss.vae_lambda * terms["regulariser"]
        return rec

    # --- the run ----------------------------------------------------------------------

    def fit(self) -> Path:
        """Train every remaining stage, then write the loss curve; returns the run folder."""
        for si in range(self.state.stage, len(self.config.stages())):
            self.run_stage(si)
        return self.finish()

    def _start(self) -> None:
        if self._started:
            return
        self._started = True
        if self.ctx.is_main:
            atomic.ensure_writable_dir(self.out)
            atomic.write_text(self.out / "config.json", self.config.dumps())
            if self._resume_ckpt is not None:
                metrics.truncate(self.metrics_path, self.state.step)
            else:  # a fresh start: nothing of a replaced run may stay beside the new config
                for stale in (self.metrics_path, self.ckpt_path, self.out / LOSS_CURVE):
                    stale.unlink(missing_ok=True)
        if self.progress:
            from tqdm import tqdm

            total = self.config.stage_iterations() * len(self.config.stages())
            self._bar = tqdm(total=total, initial=self.state.step, desc=self.config.preset, unit="it", dynamic_ncols=True)
        self._t0 = time.perf_counter()

    def finish(self) -> Path:
        """Close the progress bar, draw the loss curve; under DDP every rank ends with rank 0's model."""
        self.fit_prior()
        if self.ctx.distributed:  # DDP syncs parameters; batch-norm running statistics stay per rank
            for b in self.model.buffers():
                torch.distributed.broadcast(b, src=0)
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self.ctx.is_main:
            rows = metrics.read(self.metrics_path)
            if rows:
                cfg = self.config
                metrics.plot(rows, self.out / LOSS_CURVE, f"{cfg.preset}: {cfg.model.kind}, {cfg.optim.schedule}")
            if self.state.complete and self.existing_handles() == 0:
                print(
                    f"shapehandles: warning: {self.out}: the trained model switches off every handle (existence"
                    " < 0.5 on a training batch); P and C are both 0 there, the set losses' trivial minimum",
                    file=sys.stderr,
                )
        self.ctx.barrier()
        return self.out

    def fit_prior(self) -> None:
        """Fit a finished VAE's sampling prior (:mod:`shapehandles.models.prior`) to the codes ``Q(x)``
        of every training shape (eval mode, no noise) and save it with the weights. Rank 0 fits;
        the buffers then reach every rank with the others. A resumed finished run keeps its prior."""
        prior = self.model.prior
        if prior is None or not self.state.complete or prior.is_fitted:
            return
        if self.ctx.is_main:
            sets = [torch.as_tensor(self.stream.dataset[i]["params"], dtype=torch.float32)
                    for i in range(len(self.stream.dataset))]
            was_training = self.model.training
            self.model.eval()
            codes = []
            try:
                with torch.no_grad():
                    for start in range(0, len(sets), 256):
                        chunk = sets[start : start + 256]
                        params = torch.nn.utils.rnn.pad_sequence(chunk, batch_first=True).to(self.device)
                        mask = torch.arange(params.shape[1], device=self.device) < torch.tensor(
                            [len(s) for s in chunk], device=self.device)[:, None]
                        codes.append(self.model.encode(params, mask))
            finally:
                self.model.train(was_training)
            prior.fit(torch.cat(codes), self.config.loss.vae_c, seed=self.config.seed)
            self._save(self._last_opt)

    def existing_handles(self) -> int:
        """How many handles the model keeps (existence > 0.5, eval mode) on the first training batch."""
        was_training = self.model.training
        self.model.eval()
        try:
            with torch.no_grad():
                x, mask = batch_inputs(self.model, self.stream.batch(0, self.device))
                existence = self.model(x, mask)[2]
        finally:
            self.model.train(was_training)
        return int((existence > EXISTS).sum())

    def run_stage(self, si: int) -> None:
        """Train stage ``si`` (``config.stages()[si]``) from where the run stands to its end."""
        self._start()
        cfg, ctx = self.config, self.ctx
        stages, per_stage = cfg.stages(), cfg.stage_iterations()
        stage = stages[si]
        trained = set_stage(self.model, stage)
        opt = self._last_opt = torch.optim.Adam(trained, lr=cfg.optim.lr)
        start = 0
        ck = self._resume_ckpt
        if ck is not None and ck.state.stage == si:
            start = ck.state.iteration
            if ck.optimizer:
                ckpt_io.load_optimizer(opt, ck.optimizer, ck.state.optimizer)
            if ck.rng is not None:
                torch.set_rng_state(ck.rng)
        self._resume_ckpt = None
        net: torch.nn.Module = self.model
        if ctx.distributed:
            from torch.nn.parallel import DistributedDataParallel as DDP

            net = DDP(self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        for it in range(start, per_stage):
            step = si * per_stage + it
            if cfg.optim.lr_decay == "cosine":  # a function of the iteration alone: resumes exactly
                for group in opt.param_groups:
                    group["lr"] = cfg.optim.lr * 0.5 * (1 + math.cos(math.pi * it / per_stage))
            terms = self._forward(net, self.stream.batch(step, self.device), step)
            loss = self._loss(stage, terms)
            if not torch.isfinite(loss):
                raise ShapeHandlesError(f"training diverged at iteration {step}: loss is {loss.item()}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            last = it + 1 == per_stage
            final = last and si + 1 == len(stages)
            if last and not final:  # the next stage starts with a fresh optimizer
                self.state = ckpt_io.TrainState(stage=si + 1, iteration=0, step=step + 1)
            else:
                self.state = ckpt_io.TrainState(stage=si, iteration=it + 1, step=step + 1, complete=final)
            values = {"loss": float(loss.detach()), **{k: float(v.detach()) for k, v in terms.items()}}
            if ctx.is_main and ((step + 1) % cfg.log_every == 0 or last):
                row = {"step": step + 1, "stage": stage, **values, "time_s": round(time.perf_counter() - self._t0, 3)}
                metrics.append(self.metrics_path, row)
            if (step + 1) % cfg.checkpoint_every == 0 or last:
                self._save(opt if self.state.stage == si else None)
            if self._bar is not None:
                self._bar.update(1)
                self._bar.set_postfix({"stage": stage, **{k[:4]: f"{v:.4g}" for k, v in values.items()}})


def run(config: TrainConfig, progress: bool = True, resume: bool = False, overwrite: bool = False) -> Path:
    """Train ``config`` (under torchrun too) and return the run folder holding the checkpoint.

    A run folder that already holds a checkpoint needs ``resume`` (continue it) or
    ``overwrite`` (replace it); the check runs on every rank before the process group forms.
    """
    config = dataclasses.replace(config).validate()
    if config.out is None:
        raise ShapeHandlesError("no run folder given: pass -o RUN_DIR (config.out)")
    ckpt_io.check_run_folder(config.out, config.data, resume, overwrite)
    ctx = setup(config.device)
    try:
        supervised = config.loss.objective == "supervised"  # else any prepared dataset: only its points are used
        dataset = open_dataset(config.data, config.split, config.model.handle_type if supervised else None)
        return Trainer(config, dataset, ctx, resume=resume, progress=progress).fit()
    finally:
        ctx.close()

