"""The training stages as click commands: ``motionmae train ...`` and ``python -m motionmae_core.training ...``."""

from __future__ import annotations

import json
from dataclasses import replace

import click
import torch
import torch.distributed

from ..model.checkpoint import CheckpointError, save_average
from ..model.config import DECODERS, MODEL_SIZES
from .data import H36M, TRAINING_DATASETS
from .loop import STAGE_DEFAULTS, TrainingConfig
from .stages import finetune, pretrain, train_phase_module


def _settings_options(command):
    options = [
        click.option(
            "--data",
            "data_dir",
            required=True,
            multiple=True,
            type=click.Path(exists=True),
            help="Folder of BVH files (Bandai-Namco-1/2 or LAFAN1 names) or a clip pack of its train split "
            "(`motionmae pack`), or Human3.6M's h3.6m/dataset with --dataset h36m; its train split is used. "
            "Repeat it to train on several folders of one skeleton.",
        ),
        click.option(
            "--out",
            "out_dir",
            required=True,
            type=click.Path(file_okay=False),
            help="Folder for <stage>.pt and <stage>-log.jsonl.",
        ),
        click.option(
            "--dataset",
            type=click.Choice(TRAINING_DATASETS),
            default=None,
            help="Dataset: BVH naming scheme (detected from the file names when left out) or h36m.",
        ),
        click.option("--steps", type=int, default=None, help="Most optimisation steps."),
        click.option("--minutes", type=float, default=None, help="Most minutes of optimisation."),
        click.option("--batch-size", type=int, default=None, help="Windows per step and process."),
        click.option("--lr", "learning_rate", type=float, default=None, help="Peak learning rate."),
        click.option("--seed", type=int, default=None),
        click.option("--checkpoint-every", type=int, default=None, help="Steps between checkpoints."),
        click.option("--validate-every", type=int, default=None, help="Steps between validations."),
        click.option(
            "--faster",
            type=click.FloatRange(min=1.0, min_open=True),
            multiple=True,
            help="Also train on the BVH clips played this many times as fast (repeat for several speeds).",
        ),
        click.option("--threads", type=int, default=None, help="CPU threads per process (torch.set_num_threads)."),
        click.option("--resume", is_flag=True, help="Continue from <out>/<stage>.pt."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _settings(stage: str, options: dict) -> TrainingConfig:
    if options.get("dataset") == H36M or len(options["data_dir"]) == 1:
        options["data_dir"] = options["data_dir"][0]
    threads = options.pop("threads")
    if threads:
        torch.set_num_threads(threads)
    names = ("steps", "minutes", "batch_size", "learning_rate", "seed", "checkpoint_every", "validate_every")
    changes = {name: options.pop(name) for name in names}
    changes["faster"] = tuple(options.pop("faster")) or None
    return replace(STAGE_DEFAULTS[stage], **{name: value for name, value in changes.items() if value is not None})


@click.group("train")
def train_commands():
    """Train MotionMAE: the phase module (pae), then pretrain, then finetune (and average two fine-tunings)."""


@train_commands.command("pae")
@_settings_options
@click.option("--size", type=click.Choice(sorted(MODEL_SIZES)), default="small", show_default=True)
def pae_command(**options):
    """Train the periodic autoencoder of the phase loss."""
    settings = _settings("pae", options)
    _run_stage(train_phase_module, settings=settings, **options)


@train_commands.command("pretrain")
@_settings_options
@click.option(
    "--phase",
    "phase_checkpoint",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="The pae stage's checkpoint (needed by the +P decoders).",
)
@click.option("--size", type=click.Choice(sorted(MODEL_SIZES)), default="small", show_default=True)
@click.option("--decoder", type=click.Choice(DECODERS), default=None, help="Decoder ablation (default K+P).")
@click.option(
    "--attention",
    type=click.Choice(["divided", "joint"]),
    default=None,
    help="Space-time attention (default divided; paper size: joint).",
)
@click.option("--window", type=int, default=None, help="Frames per window (default 65; H36M-PRED: 35).")
def pretrain_command(**options):
    """Pre-train MotionMAE under unstructured space-time masking."""
    settings = _settings("pretrain", options)
    _run_stage(pretrain, settings=settings, **options)


@train_commands.command("finetune")
@_settings_options
@click.option(
    "--init",
    "init_checkpoint",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="The pretrain stage's checkpoint.",
)
@click.option(
    "--masks",
    type=click.Choice(["mixture", "prediction"]),
    default="mixture",
    show_default=True,
    help="mixture: in-betweening, keys and prediction (the shipped model); prediction: 10 frames known.",
)
def finetune_command(**options):
    """Fine-tune MotionMAE for in-betweening, keyframe infill and prediction."""
    settings = _settings("finetune", options)
    _run_stage(finetune, settings=settings, **options)


@train_commands.command("average")
@click.argument("first", type=click.Path(exists=True, dir_okay=False))
@click.argument("second", type=click.Path(exists=True, dir_okay=False))
@click.option("--share", type=click.FloatRange(0.0, 1.0), required=True, help="SECOND's share of the weights.")
@click.option("--out", "target", required=True, type=click.Path(dir_okay=False), help="The averaged checkpoint.")
def average_command(first, second, share, target):
    """Average the weights of FIRST and SECOND, a fine-tuning of FIRST (a weight-space ensemble)."""
    try:
        click.echo(save_average(first, second, share, target))
    except CheckpointError as error:
        raise click.ClickException(str(error)) from None


def _run_stage(stage_function, **arguments) -> None:
    """Runs a stage for a command: a bad input is an error message, not a traceback."""
    try:
        record = stage_function(**arguments)
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error)) from None
    if record:
        click.echo(json.dumps(record))


def add_training_commands(group: click.Group) -> None:
    """Adds ``train pae | pretrain | finetune | average`` to a click group (the project's ``motionmae``)."""
    group.add_command(train_commands)


main = train_commands

if __name__ == "__main__":
    main()
