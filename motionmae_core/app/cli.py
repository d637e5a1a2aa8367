"""The ``motionmae`` command line."""

from __future__ import annotations

import contextlib
import json
import os
import zipfile
from pathlib import Path

import click
import numpy as np

from .. import runtime
from ..data import h36m_onto, h36m_windows, windows
from ..data.windows import DATASETS
from ..evaluation import benchmark, bn2_prediction, prediction, speed
from ..model import export
from ..motion import rotations, stopping
from ..training.commands import add_training_commands
from . import example, fill_job
from .blender import blender_function


@click.group()
def main():
    """MotionMAE: motion in-betweening, keyframe infill and prediction."""


@main.command()
@click.option(
    "--data",
    "data_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Directory of BVH files (Bandai-Namco-2 or LAFAN1 naming).",
)
@click.option(
    "--checkpoint",
    "checkpoints",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="A trained model to score next to the baselines; repeatable.",
)
@click.option(
    "--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), help="Write {method: {metric: {n: value}}}."
)
@click.option(
    "--protocol",
    type=click.Choice([*sorted(benchmark.PROTOCOLS), "prediction"]),
    default="mib",
    show_default=True,
    help="mib: in-betweening (LAFAN1 protocol); keys: keyframe infill; prediction: 10 frames known, rest predicted.",
)
@click.option("--dataset", type=click.Choice(DATASETS), help="Naming scheme of the files; detected when not given.")
def bench(data_dir: Path, checkpoints: tuple[Path, ...], json_path: Path | None, protocol: str, dataset: str | None):
    """Score the baselines (and checkpoints) on the test split: docs/benchmark.md sections 1 and 2."""
    _check_output_file(json_path, "--json")  # before the benchmark's minutes, not after them
    methods = _checkpoint_methods(checkpoints, benchmark.baseline_methods())
    if protocol == "keys":
        methods.update(_blender_methods())
    try:
        if protocol == "prediction":
            result = bn2_prediction.run_bn2_prediction(data_dir, methods, dataset)
            table = bn2_prediction.format_bn2_prediction_table(result)
        else:
            result = benchmark.run_benchmark(data_dir, protocol, methods, dataset)
            table = benchmark.format_table(result)
    except (FileNotFoundError, ValueError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(table)
    if json_path is not None:
        _write_json(json_path, result.scores)
        click.echo(f"\nwrote {json_path}")


@main.command("bench-h36m")
@click.option(
    "--data",
    "data_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Human3.6M exponential-map folder holding S1, S5, ... (h3.6m/dataset).",
)
@click.option(
    "--checkpoint",
    "checkpoints",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="A model trained on the Human3.6M prediction skeleton, scored next to zero velocity; repeatable.",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write {method: {metric: {ms: value}}}, per-action scores under each method's 'per_action'.",
)
@click.option(
    "--subject",
    default=h36m_windows.TEST_SUBJECT,
    show_default=True,
    type=click.Choice([h36m_windows.TEST_SUBJECT, *h36m_windows.VALIDATION_SUBJECTS]),
    help="Whose windows to score: the test subject, or the validation subject to choose between models.",
)
def bench_h36m(data_dir: Path, checkpoints: tuple[Path, ...], json_path: Path | None, subject: str):
    """Score zero velocity (and checkpoints) on H36M-PRED: docs/benchmark.md section 3."""
    _check_output_file(json_path, "--json")
    methods = _checkpoint_methods(
        checkpoints, prediction.baseline_methods(), frame_time=1.0 / h36m_windows.FRAME_RATE_HZ
    )
    try:
        result = prediction.run_h36m_benchmark(data_dir, methods, subject=subject)
    except (FileNotFoundError, ValueError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(prediction.format_h36m_table(result))
    if json_path is not None:
        _write_json(json_path, result.to_json())
        click.echo(f"\nwrote {json_path}")


def _check_output_file(path: Path | None, option: str) -> None:
    """Refuses, before any work, a file the command could not write: a folder in the way, or a parent
    folder that is a file or read-only. Missing folders are made when the file is written."""
    if path is None:
        return
    if path.is_dir():
        raise click.BadParameter(f"{path} is a folder; give a file name", param_hint=option)
    problem = fill_job.output_folder_problem(path.parent)
    if problem is not None:
        raise click.BadParameter(f"cannot write {path}: {problem}", param_hint=option)


@contextlib.contextmanager
def _staged_file(path: Path):
    """A path in a hidden folder beside ``path`` to write to, renamed onto ``path`` when the block succeeds;
    on any error (or SIGTERM) ``path`` keeps what it held and the hidden folder goes."""
    with fill_job.staging_folder(path.parent, prefix=f".{path.name}.") as staging:
        yield staging / path.name
        os.replace(staging / path.name, path)


def _write_json(path: Path, value) -> None:
    try:
        text = json.dumps(value, indent=2, allow_nan=False) + "\n"  # nan is not JSON
    except ValueError as error:
        raise click.ClickException(f"not writing {path}: the scores hold nan or inf ({error})") from error
    try:
        with _staged_file(path) as staged:
            staged.write_text(text)
            if staged.read_text() != text:
                raise OSError(f"writing {path} failed (a full disk?)")
    except stopping.Stopped as stop:
        _exit_stopped(stop)
    except OSError as error:
        raise click.ClickException(f"cannot write {path}: {error}") from error


def _exit_stopped(stop: stopping.Stopped):
    """The exit of a process ended by a signal: 128 + its number, as a shell reports it."""
    click.echo(f"Error: {stop}", err=True)
    raise SystemExit(128 + stop.signal_number)


def _checkpoint_methods(checkpoints, baselines: dict, frame_time: float = 1 / 30) -> dict:
    """Each checkpoint as a method named after its file, filled through the engine."""
    methods = {}
    for path in checkpoints:
        if path.stem in methods or path.stem in baselines:
            raise click.BadParameter(f"two methods would be named {path.stem!r}", param_hint="--checkpoint")
        methods[path.stem] = benchmark.engine_method(load_checkpoint_or_exit(path), frame_time=frame_time)
    return methods


@main.command()
@click.argument("take", required=False, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--keys", "key_spec", default="every:10", show_default=True, help=fill_job.KEY_SPEC_HELP)
@click.option(
    "--model",
    "model_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Exported weights (.npz) or a checkpoint (.pt); default: the shipped model.",
)
@click.option("--interpolation", is_flag=True, help="Fill with SLERP/LERP interpolation instead of the model.")
@click.option(
    "-o",
    "--output-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("motionmae-output"),
    show_default=True,
)
def fill(take: Path | None, key_spec: str, model_path: Path | None, interpolation: bool, output_dir: Path):
    """Fill a BVH take between its keys: writes the filled BVH, a PNG and (with bpy) a .blend.

    With no TAKE, runs the built-in example: five keyed poses of a wave, filled by the model.
    """
    try:
        fill_job.check_output_dir(output_dir)  # before the work, not after it
        model = "interpolation" if interpolation else load_fill_model(model_path or _shipped_model())
        if take is None:
            motion, known_frames = example.example_motion(*_neutral_pose(model))
            truth = False
        else:
            motion = fill_job.load_take(take)
            known_frames = fill_job.known_frames_from_spec(key_spec, motion.num_frames)
            truth = True
        label = "interpolation" if interpolation else "MotionMAE"
        result = fill_job.run_fill_job(motion, known_frames, model, output_dir, label=label, truth=truth)
    except stopping.Stopped as stop:
        _exit_stopped(stop)
    except (OSError, ValueError) as error:  # bad files, key specs and fills all say what went wrong
        raise click.ClickException(str(error)) from error
    click.echo(f"filled {result.filled_frames} of {motion.num_frames} frames of {motion.name} with {result.method}")
    for path in (result.bvh, result.png, result.blend):
        if path is not None:
            click.echo(f"wrote {path}")


def _shipped_model() -> Path:
    path = runtime.shipped_model_path()
    if path is None:
        raise click.ClickException("this install ships no model: pass --model FILE or --interpolation")
    return path


def _neutral_pose(model):
    if isinstance(model, str):
        raise click.ClickException("the built-in example needs a model (its neutral pose); give a BVH take instead")
    # the mean pose of the model's training data (its feature statistics) is its neutral pose
    neutral_rotations = rotations.rotation_6d_to_matrix(np.asarray(model.rotation_mean, dtype=np.float64))
    return model.skeleton, neutral_rotations, float(np.asarray(model.position_mean)[0, 1])


def _blender_methods() -> dict:
    """Blender's own Bezier interpolation of the keys, measured in Blender when bpy is installed."""
    try:
        blender_bezier_between_keys = blender_function("bezier_between_keys")
    except ImportError as error:
        click.echo(f"the blender_bezier baseline is left out: {error}", err=True)
        return {}
    return {"blender_bezier": lambda root, local, known, skeleton: blender_bezier_between_keys(root, local, known)}


@main.command()
@click.argument("data_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("pack_path", metavar="PACK", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--split", type=click.Choice(windows.SPLITS), default="train", show_default=True)
@click.option("--dataset", type=click.Choice(DATASETS), help="Naming scheme of the files; detected when not given.")
@click.option(
    "--onto",
    type=click.Path(exists=True, path_type=Path),
    help="DATA_DIR is Human3.6M's h3.6m/dataset: carry its takes onto the skeleton and frame rate of this "
    "Bandai-Namco BVH folder or pack (test split: subject S5).",
)
def pack(data_dir: Path, pack_path: Path, split: str, dataset: str | None, onto: Path | None):
    """Write one split of a BVH folder as a single compact file (a clip pack): `train ... --data
    PACK` reads it in place of the folder, e.g. on a training machine the BVH files are not on."""
    if onto is not None and dataset is not None:
        raise click.UsageError("--dataset names a BVH folder's files; with --onto, DATA_DIR is Human3.6M's")
    _check_output_file(pack_path, "PACK")
    try:
        with _staged_file(pack_path) as staged:
            if onto is None:
                _check_pack(windows.write_clip_pack(data_dir, staged, split, dataset))
            else:
                _check_pack(h36m_onto.write_h36m_pack(data_dir, onto, staged, split))
        written = pack_path
    except stopping.Stopped as stop:
        _exit_stopped(stop)
    except (OSError, ValueError) as error:  # unreadable or bad BVH files, a full disk
        raise click.ClickException(str(error)) from error
    click.echo(f"wrote {written} ({written.stat().st_size / 1e6:.1f} MB, the {split} split of {data_dir})")


def _check_pack(path: Path) -> None:
    """The pack is a zip of arrays: read it back whole (checksums included) before it replaces anything."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
    except zipfile.BadZipFile as error:
        raise OSError(f"writing the pack failed (a full disk?): {error}") from None
    if damaged is not None:
        raise OSError(f"writing the pack failed (a full disk?): {damaged} is damaged")


def load_fill_model(path: Path):
    """A model file: exported torch-free weights (.npz, what Blender uses) or a torch checkpoint."""
    if not path.is_file():
        raise click.ClickException(f"{path}: no such model file")
    if path.suffix != ".npz":
        return load_checkpoint_or_exit(path)
    try:
        return runtime.load_model(path)
    except (OSError, ValueError) as error:  # the loader's messages name the file
        raise click.ClickException(str(error)) from error


def load_checkpoint_or_exit(path: Path):
    try:
        from ..model.checkpoint import load_model
    except ModuleNotFoundError as error:
        if error.name != "motionmae_core.model.checkpoint":
            raise click.ClickException(f"cannot load {path}: {error}") from error
        raise click.ClickException(
            f"cannot load {path}: this installation has no model support (motionmae_core.model.checkpoint is missing)"
        ) from error
    try:
        return load_model(path)
    except (OSError, ValueError) as error:  # the loader's messages name the file
        raise click.ClickException(str(error)) from error


add_training_commands(main)
export.add_export_command(main)
speed.add_speed_command(main)
