"""The torch-free MotionMAE runtime: inference in numpy from exported weights.

Blender ships numpy, not torch, so the add-on fills gaps with this package.
:mod:`motionmae_core.model.export` turns a torch checkpoint into one .npz file
(:mod:`.weights`), and :func:`load_model` gives a model with the engine's
model protocol whose ``complete`` equals the torch model's within float32
rounding. The add-on vendors this package, so it imports only numpy and its
siblings, relatively; never torch.
"""

from __future__ import annotations

import os
from pathlib import Path

from .network import RuntimeModel
from .weights import FORMAT, VERSION, check_arrays, read_weights

WEIGHTS_DIR = Path(__file__).parents[1] / "weights"


def shipped_model_path() -> Path | None:
    """The default model's exported weights, when this install ships them."""
    files = sorted(WEIGHTS_DIR.glob("*.npz")) if WEIGHTS_DIR.is_dir() else []
    return files[0] if files else None


def load_model(path: str | os.PathLike) -> RuntimeModel:
    """The model of an exported weights file; a wrong or damaged file raises a ValueError naming it."""
    return RuntimeModel(read_weights(path))


def model_from_arrays(arrays: dict, source: str = "weights") -> RuntimeModel:
    """The model of a weights file's contents (name -> array) before they are written."""
    return RuntimeModel(check_arrays(arrays, source))


__all__ = ["FORMAT", "VERSION", "RuntimeModel", "load_model", "model_from_arrays", "shipped_model_path"]
