"""Train a handle model from a preset: shapehandles train PRESET --data DIR -o RUN [--overrides]

Presets (the paper's experiments): cuboid-parse, spheremesh-parse, cuboid-ae, cuboid-vae,
spheremesh-vae (Fig. 1), ablation-joint, ablation-l2; the unsupervised baselines unsupervised-cuboid and
unsupervised-superquadric (docs/training.md). Every config field is a flag (``shapehandles train cuboid-parse
--help``). The run folder gets config.json, checkpoint.safetensors, metrics.jsonl and
loss_curve.png; ``--resume`` continues from its checkpoint. A folder that already holds a
checkpoint is refused unless ``--resume`` or ``--overwrite`` says what to do with it. Under
``torchrun`` the same command trains with DDP (see docs/training.md).
"""

from __future__ import annotations

import tyro

from shapehandles.train.config import PRESETS, TrainConfig

Preset = tyro.extras.subcommand_type_from_defaults(PRESETS, prefix_names=False)


@tyro.conf.configure(tyro.conf.CascadeSubcommandArgs)
def main(
    config: tyro.conf.OmitArgPrefixes[Preset],  # type: ignore[valid-type]
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> None:
    """Train ``config``.

    Args:
        config: the preset, then its fields as flags.
        resume: continue the run folder's checkpoint (same result as an uninterrupted run).
        overwrite: start afresh in a run folder that holds a finished or stopped run, replacing it.
        progress: show the progress bar with the loss terms on stderr.
    """
    import os

    from shapehandles.train import run

    assert isinstance(config, TrainConfig)
    out = run(config, progress=progress, resume=resume, overwrite=overwrite)
    if int(os.environ.get("RANK", "0")) == 0:
        print(out / "checkpoint.safetensors")
