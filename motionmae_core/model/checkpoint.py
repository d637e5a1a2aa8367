"""One file per trained model: everything needed to use it, and nothing that can run code.

A checkpoint is a dict of plain tensors, dicts, lists, strings and numbers
written with ``torch.save`` and read with ``torch.load(weights_only=True)``,
so a model file downloaded from anywhere cannot execute code when loaded:

- ``format``, ``version``: what the file is;
- ``config``: the :class:`~motionmae_core.model.config.ModelConfig` as a dict;
- ``skeleton``: joint names, parents and offsets the model was trained on;
- ``statistics``: the token feature normalisation (``features``) and the
  phase module's input normalisation (``phase``);
- ``phase``: the periodic autoencoder's weights (the phase loss; not needed
  for inference), ``model``: the network's weights (absent after the PAE stage);
- ``training``: stage, step, seed, data, wall-clock seconds, and the optimiser
  state so that a run can resume.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from ..motion.skeleton import Skeleton
from .config import ModelConfig
from .motionmae import FeatureStatistics, MotionMAE
from .phase import PeriodicAutoencoder

FORMAT = "motionmae-checkpoint"
# 2: hidden tokens embed the first guess, the decoder corrects it; 3: that guess is a cubic between
# keys (a model corrects the guess it was trained with, so an older file cannot be read as new)
VERSION = 3


class CheckpointError(ValueError):
    """A file that is not a usable MotionMAE checkpoint; the message names it."""


def save_checkpoint(
    path: str | os.PathLike,
    config: ModelConfig,
    skeleton: Skeleton,
    training: dict,
    model: MotionMAE | None = None,
    phase_model: PeriodicAutoencoder | None = None,
    optimizer: torch.optim.Optimizer | None = None,
) -> Path:
    """Writes the checkpoint atomically and returns the path."""
    path = Path(path)
    statistics = {}
    if model is not None:
        statistics["features"] = model.statistics().to_dict()
    if phase_model is not None:
        statistics["phase"] = phase_model.statistics()
    checkpoint = {
        "format": FORMAT,
        "version": VERSION,
        "config": config.to_dict(),
        "skeleton": {
            "names": list(skeleton.names),
            "parents": [int(p) for p in skeleton.parents],
            "offsets": torch.from_numpy(np.asarray(skeleton.offsets, dtype=np.float64)),
        },
        "statistics": statistics,
        "phase": None if phase_model is None else _cpu_state(phase_model),
        "model": None if model is None else _cpu_state(model),
        "training": dict(training),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
    }
    return _write(checkpoint, path)


def _write(checkpoint: dict, path: Path) -> Path:
    """Atomically: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(checkpoint, temporary)
    os.replace(temporary, path)
    return path


def save_without_optimizer(source: str | os.PathLike, target: str | os.PathLike) -> Path:
    """A copy of a checkpoint without the optimizer state, which only resuming needs: the shipped
    model is a third of the size."""
    checkpoint = load_checkpoint(source)
    checkpoint["optimizer"] = None
    return _write(checkpoint, Path(target))


def _cpu_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {name: value.detach().cpu().clone() for name, value in module.state_dict().items()}


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint's dict, checked for format and version."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several kinds for truncated, foreign or unsafe files
        raise CheckpointError(
            f"{path}: not a readable MotionMAE checkpoint ({type(error).__name__}: {error})"
        ) from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a MotionMAE checkpoint (no {FORMAT!r} format tag)")
    version = checkpoint.get("version")
    if version != VERSION:
        is_older = isinstance(version, int) and version < VERSION
        older = ", trained for an older first guess: retrain it" if is_older else ""
        raise CheckpointError(
            f"{path}: checkpoint format version {version!r}{older}; this program reads version {VERSION}"
        )
    missing = {"config", "skeleton", "statistics", "phase", "model", "training"} - set(checkpoint)
    if missing:
        raise CheckpointError(f"{path}: damaged checkpoint, missing {', '.join(sorted(missing))}")
    return checkpoint


def checkpoint_config(checkpoint: dict, path) -> ModelConfig:
    try:
        return ModelConfig.from_dict(checkpoint["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: damaged checkpoint, bad config ({error})") from None


def checkpoint_skeleton(checkpoint: dict, path) -> Skeleton:
    values = checkpoint["skeleton"]
    try:
        return Skeleton(values["names"], np.asarray(values["parents"]), values["offsets"].numpy())
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise CheckpointError(f"{path}: damaged checkpoint, bad skeleton ({error})") from None


def model_from_checkpoint(checkpoint: dict, path) -> MotionMAE:
    if checkpoint["model"] is None:
        raise CheckpointError(f"{path}: holds no model weights (a {checkpoint['training'].get('stage')!r} checkpoint)")
    try:
        statistics = FeatureStatistics.from_dict(checkpoint["statistics"]["features"])
        model = MotionMAE(checkpoint_config(checkpoint, path), checkpoint_skeleton(checkpoint, path), statistics)
        model.load_state_dict(checkpoint["model"])
    except (KeyError, RuntimeError, TypeError) as error:
        raise CheckpointError(f"{path}: damaged checkpoint, model weights do not load ({error})") from None
    return model


def phase_model_from_checkpoint(checkpoint: dict, path) -> PeriodicAutoencoder:
    if checkpoint["phase"] is None:
        raise CheckpointError(f"{path}: holds no phase module")
    config = checkpoint_config(checkpoint, path)
    skeleton = checkpoint_skeleton(checkpoint, path)
    try:
        phase_model = PeriodicAutoencoder(skeleton.num_joints, config.phase)
        phase_model.load_state_dict(checkpoint["phase"])
        statistics = checkpoint["statistics"]["phase"]
        phase_model.set_statistics(statistics["curve_mean"], statistics["curve_std"])
    except (KeyError, RuntimeError, TypeError) as error:
        raise CheckpointError(f"{path}: damaged checkpoint, phase module does not load ({error})") from None
    return phase_model


def load_model(path: str | os.PathLike) -> MotionMAE:
    """The trained network of a checkpoint, in eval mode on the CPU."""
    return model_from_checkpoint(load_checkpoint(path), path).eval()


def average_checkpoints(first: str | os.PathLike, second: str | os.PathLike, share: float) -> dict:
    """The checkpoint whose network weights are ``(1 - share) first + share second``: a weight-space
    ensemble of two fine-tunings of one model (WiSE-FT, Wortsman et al. 2022), which keeps much of what the
    second learned while staying close to the first where it is good. The two must share config, skeleton
    and feature statistics, and the second must descend from the first (fine-tuned from it, ``--init``), or
    the average of their weights means nothing; the rest (phase module, training record) is the second's."""
    if not 0.0 <= share <= 1.0:
        raise CheckpointError(f"the share of {second} must lie in [0, 1], not {share}")
    base, tuned = load_checkpoint(first), load_checkpoint(second)
    for part in ("config", "skeleton"):
        if repr(base[part]) != repr(tuned[part]):
            raise CheckpointError(f"{first} and {second} differ in {part}: their weights cannot be averaged")
    if not all(
        torch.equal(value, tuned["statistics"]["features"][name])
        for name, value in base["statistics"]["features"].items()
    ):
        raise CheckpointError(f"{first} and {second} normalise their features differently: cannot be averaged")
    if base["model"] is None or tuned["model"] is None:
        raise CheckpointError(f"{first} and {second} must both hold model weights")
    model = {
        name: torch.lerp(value, tuned["model"][name], share) if value.is_floating_point() else tuned["model"][name]
        for name, value in base["model"].items()
    }
    training = {
        **tuned["training"],
        "stage": "average",
        "average": {"first": str(first), "second": str(second), "share": share},
    }
    return {**tuned, "model": model, "optimizer": None, "training": training}


def save_average(first, second, share: float, target: str | os.PathLike) -> Path:
    """:func:`average_checkpoints` written to ``target``."""
    return _write(average_checkpoints(first, second, share), Path(target))
