"""Exports a trained model for the torch-free runtime: a checkpoint becomes one .npz file.

The file (format in :mod:`motionmae_core.runtime.weights`) holds plain
arrays only, so numpy reads it with ``allow_pickle=False``. Before it is
written, the runtime is built from it and run next to the torch model on a
check window: an export that the runtime would not reproduce is refused,
rather than shipped to Blender.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import click
import numpy as np
from torch import nn

from .. import runtime
from ..motion import rotations
from ..runtime.layers import LAYER_NORM_EPS
from .checkpoint import load_model
from .motionmae import MotionMAE

ACTIVATION_NAMES = {"tanh": "gelu_tanh", "none": "gelu_erf"}  # nn.GELU's ``approximate`` -> the file's name
CHECK_TOLERANCE = 1e-3  # on quaternion components; float32 rounding differences stay far below it


def runtime_arrays(model: MotionMAE) -> dict[str, np.ndarray]:
    """Everything the runtime needs of ``model``, as the weights file's arrays (name -> array)."""
    _check_layer_norms(model)
    skeleton = model.skeleton
    arrays = {
        "format": np.array(runtime.FORMAT),
        "version": np.array(runtime.VERSION),
        "config": np.array(json.dumps(model.config.to_dict())),
        "activation": np.array(_activation(model)),
        "skeleton/names": np.array(list(skeleton.names)),
        "skeleton/parents": np.asarray(skeleton.parents, dtype=np.int64),
        "skeleton/offsets": np.asarray(skeleton.offsets, dtype=np.float64),
    }
    for name, value in model.statistics().to_dict().items():
        arrays[f"statistics/{name}"] = value.numpy().astype(np.float32)
    for name, value in model.state_dict().items():
        arrays[f"parameters/{name}"] = value.detach().cpu().numpy().astype(np.float32)
    return arrays


def _activation(model: MotionMAE) -> str:
    """The network's GELU form, by its name in the file; what the runtime cannot compute is refused."""
    forms = {module.approximate for module in model.modules() if isinstance(module, nn.GELU)}
    if len(forms) != 1 or not forms <= set(ACTIVATION_NAMES):
        raise ValueError(f"the runtime runs networks with one GELU form ({sorted(ACTIVATION_NAMES)}), not {forms}")
    return ACTIVATION_NAMES[forms.pop()]


def _check_layer_norms(model: MotionMAE) -> None:
    epsilons = {module.eps for module in model.modules() if isinstance(module, nn.LayerNorm)}
    if epsilons != {LAYER_NORM_EPS}:
        raise ValueError(f"the runtime's layer norms use eps {LAYER_NORM_EPS}, the model's {sorted(epsilons)}")


def check_window(model: MotionMAE, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One window (batch 1) about the model's mean pose, with an in-betweening gap and partial keys."""
    rng = np.random.default_rng(seed)
    frames, joints = model.window_length, model.skeleton.num_joints
    mean_pose = rotations.rotation_6d_to_quaternion(model.rotation_mean.cpu().numpy().astype(np.float64))
    turns = rotations.axis_angle_to_quaternion(0.3 * rng.standard_normal((1, frames, joints, 3)))
    quaternions = rotations.quaternion_multiply(mean_pose, turns)
    root = model.position_mean[0].cpu().numpy() + np.cumsum(rng.standard_normal((1, frames, 3)), axis=1)
    known = np.zeros((1, frames, joints), dtype=bool)
    known[:, : min(10, frames)] = True
    known[:, -1] = True
    known[:, frames // 2] = rng.random(joints) < 0.5
    return root.astype(np.float32), quaternions.astype(np.float32), known


def check_runtime_matches(model: MotionMAE, runtime_model: runtime.RuntimeModel, source="model") -> float:
    """The largest quaternion difference between the two on :func:`check_window`; raises above the tolerance."""
    window = check_window(model)
    expected = model.complete(*window)
    actual = runtime_model.complete(*window)
    difference = float(np.abs(expected[1] - actual[1]).max())
    if not difference <= CHECK_TOLERANCE:
        raise ValueError(
            f"{source}: the runtime does not reproduce this model "
            f"(quaternions differ by {difference:.2g} on a check window)"
        )
    return difference


def export_runtime_weights(checkpoint_path: str | os.PathLike, npz_path: str | os.PathLike) -> Path:
    """Writes the checkpoint's model as runtime weights to ``npz_path`` (atomically) and returns the path."""
    npz_path = Path(npz_path)
    if npz_path.suffix != ".npz":
        raise ValueError(f"{npz_path}: exported weights must end in .npz (that is how the engine tells them)")
    model = load_model(checkpoint_path)
    arrays = runtime_arrays(model)
    check_runtime_matches(model, runtime.model_from_arrays(arrays, checkpoint_path), checkpoint_path)
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    temporary = npz_path.with_name(f".{npz_path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "wb") as file:  # a file object: np.savez would append .npz to a name
            np.savez(file, **arrays)
        os.replace(temporary, npz_path)
    finally:
        temporary.unlink(missing_ok=True)
    return npz_path


def add_export_command(group: click.Group) -> None:
    @group.command("export")
    @click.argument("checkpoint", type=click.Path(exists=True, dir_okay=False, path_type=Path))
    @click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
    def export_command(checkpoint: Path, output: Path):
        """Export CHECKPOINT's model as torch-free weights OUTPUT (.npz), what the Blender add-on runs."""
        try:
            path = export_runtime_weights(checkpoint, output)
        except (OSError, ValueError) as error:  # the messages name the file
            raise click.ClickException(str(error)) from error
        click.echo(f"wrote {path}")
