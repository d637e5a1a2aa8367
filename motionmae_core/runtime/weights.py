"""The exported weights file: one .npz of plain arrays, read without pickle.

:mod:`motionmae_core.model.export` writes it from a torch checkpoint; it holds

- ``format``, ``version``: what the file is;
- ``config``: the model configuration as a JSON string;
- ``activation``: the GELU form the network was built with (``gelu_tanh`` or ``gelu_erf``);
- ``skeleton/names``, ``skeleton/parents``, ``skeleton/offsets``: the model's skeleton;
- ``statistics/<name>``: the token feature normalisation, (J, 3) and (J, 6), float32;
- ``parameters/<name>``: every network weight, by its name in the torch model, float32.

Which parameters a configuration has, and their shapes, is written down here
once (:func:`parameter_shapes`): the loader checks a file against it, and the
export checks the torch model against it, so a model the runtime cannot run
is refused at export rather than giving wrong poses in Blender.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..motion.skeleton import Skeleton
from .layers import ACTIVATIONS

FORMAT = "motionmae-runtime-weights"
VERSION = 3  # 2: hidden tokens embed the first guess, the decoder corrects it; 3: a cubic guess
# repeated from motionmae_core.model, which imports torch (a test holds them equal)
ATTENTION_KINDS = ("divided", "joint")
DECODERS = ("B", "K", "B+P", "K+P")
FEATURES_PER_TOKEN = 9  # global position (3) + local 6D rotation (6)
STATISTICS = {"position_mean": 3, "position_std": 3, "rotation_mean": 6, "rotation_std": 6}
# the model configuration's settings; "phase" only shapes the training loss
NETWORK_SETTINGS = ("window_length", "width", "depth", "heads", "mlp_ratio", "attention", "decoder")
CONFIG_SETTINGS = (*NETWORK_SETTINGS, "phase", "frame_rate")


@dataclass(frozen=True)
class NetworkConfig:
    """The settings that shape inference, from the model configuration."""

    window_length: int
    width: int
    depth: int
    heads: int
    mlp_ratio: int
    attention: str
    decoder: str
    frame_rate: float | None = None  # of the training data; None in files written before it was recorded

    @property
    def frame_time(self) -> float | None:
        return 1.0 / self.frame_rate if self.frame_rate else None

    @property
    def uses_kinematics(self) -> bool:
        return self.decoder.startswith("K")

    @property
    def hidden_width(self) -> int:
        return self.mlp_ratio * self.width

    @classmethod
    def from_json(cls, text: str) -> NetworkConfig:
        values = json.loads(text)
        if not isinstance(values, dict):
            raise ValueError("the model configuration is not a JSON object")
        unknown = set(values) - set(CONFIG_SETTINGS)
        missing = set(NETWORK_SETTINGS) - set(values)
        if unknown or missing:
            raise ValueError(
                f"model configuration with unknown settings {sorted(unknown)} or missing settings {sorted(missing)}"
            )
        config = cls(**{name: values[name] for name in NETWORK_SETTINGS}, frame_rate=values.get("frame_rate"))
        rate = config.frame_rate
        if rate is not None and (isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0):
            raise ValueError(f"frame rate must be a positive number, not {rate!r}")
        sizes = (config.window_length, config.width, config.depth, config.heads, config.mlp_ratio)
        if not all(isinstance(size, int) and size > 0 for size in sizes):
            raise ValueError(f"sizes must be positive integers: {sizes}")
        if config.attention not in ATTENTION_KINDS or config.decoder not in DECODERS:
            raise ValueError(f"attention {config.attention!r} or decoder {config.decoder!r} is unknown to this runtime")
        if config.width % config.heads:
            raise ValueError(f"width {config.width} is not a multiple of heads {config.heads}")
        return config


def parameter_shapes(config: NetworkConfig, num_joints: int) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every parameter of the torch model with ``config``, in its naming."""
    width, hidden = config.width, config.hidden_width
    shapes: dict[str, tuple[int, ...]] = {}

    def linear(name: str, inputs: int, outputs: int) -> None:
        shapes[f"{name}.weight"] = (outputs, inputs)
        shapes[f"{name}.bias"] = (outputs,)

    def layer_norm(name: str) -> None:
        shapes[f"{name}.weight"] = (width,)
        shapes[f"{name}.bias"] = (width,)

    def attention(name: str) -> None:
        for projection in ("query", "key", "value", "output"):
            linear(f"{name}.{projection}", width, width)

    def feed_forward(name: str) -> None:
        linear(f"{name}.0", width, hidden)
        linear(f"{name}.2", hidden, width)

    def three_layers(name: str, inputs: int, outputs: int) -> None:
        linear(f"{name}.0", inputs, width)
        linear(f"{name}.2", width, width)
        linear(f"{name}.4", width, outputs)

    linear("token_embedding", FEATURES_PER_TOKEN, width)
    shapes["mask_embedding"] = (width,)
    shapes["joint_embedding"] = (num_joints, width)
    shapes["frame_embedding"] = (config.window_length, width)
    for index in range(config.depth):
        block = f"blocks.{2 * index}"  # a space-time block, then a prototype-residual block
        if config.attention == "divided":
            for kind in ("temporal", "spatial"):
                layer_norm(f"{block}.{kind}_norm")
                attention(f"{block}.{kind}_attention")
        else:
            layer_norm(f"{block}.norm")
            attention(f"{block}.attention")
        layer_norm(f"{block}.mlp_norm")
        feed_forward(f"{block}.mlp")
        prototype = f"blocks.{2 * index + 1}"
        feed_forward(f"{prototype}.temporal_mlp")
        feed_forward(f"{prototype}.spatial_mlp")
        layer_norm(f"{prototype}.norm")
    layer_norm("norm")
    if config.uses_kinematics:
        three_layers("position_block", width, 3)
        three_layers("ik_block", width + 3, 6 + 3)
    else:
        linear("position_head", width, 3)
        linear("rotation_head", width, 6)
    return shapes


@dataclass
class RuntimeWeights:
    """A weights file's contents, checked."""

    config: NetworkConfig
    activation: str
    skeleton: Skeleton
    statistics: dict[str, np.ndarray]
    parameters: dict[str, np.ndarray]


def check_arrays(arrays: dict[str, np.ndarray], source) -> RuntimeWeights:
    """The contents of a weights file (name -> array), checked for format, version,
    completeness and shapes; every problem raises a ValueError naming ``source``."""

    def damaged(problem: str) -> ValueError:
        return ValueError(f"{source}: damaged MotionMAE weights file, {problem}")

    if _text(arrays.get("format")) != FORMAT:
        raise ValueError(f"{source}: not a MotionMAE weights file (no {FORMAT!r} format tag)")
    version = arrays.get("version")
    if version is None or version.shape != () or version.dtype.kind not in "iu" or int(version) != VERSION:
        found = None if version is None else version.tolist()
        older = ", trained for an older first guess: retrain it" if isinstance(found, int) and found < VERSION else ""
        raise ValueError(f"{source}: weights format version {found!r}{older}; this program reads version {VERSION}")
    for name in ("config", "activation", "skeleton/names", "skeleton/parents", "skeleton/offsets"):
        if name not in arrays:
            raise damaged(f"missing {name!r}")
    try:
        config = NetworkConfig.from_json(_text(arrays["config"]))
    except (TypeError, ValueError) as error:
        raise damaged(f"bad config ({error})") from None
    activation = _text(arrays["activation"])
    if activation not in ACTIVATIONS:
        raise damaged(f"unknown activation {activation!r}")
    try:
        skeleton = Skeleton(
            [str(name) for name in arrays["skeleton/names"]], arrays["skeleton/parents"], arrays["skeleton/offsets"]
        )
    except (TypeError, ValueError) as error:
        raise damaged(f"bad skeleton ({error})") from None

    num_joints = skeleton.num_joints
    expected = {f"statistics/{name}": (num_joints, size) for name, size in STATISTICS.items()}
    expected.update({f"parameters/{name}": shape for name, shape in parameter_shapes(config, num_joints).items()})
    missing = sorted(set(expected) - set(arrays))
    if missing:
        raise damaged(f"missing {len(missing)} arrays: {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    unexpected = sorted(name for name in arrays if name.startswith("parameters/") and name not in expected)
    if unexpected:
        raise damaged(f"parameters this runtime does not know: {', '.join(unexpected[:5])}")
    for name, shape in expected.items():
        array = arrays[name]
        if array.shape != shape or array.dtype.kind != "f":
            raise damaged(f"{name} is {array.dtype} {array.shape}, expected float {shape}")
        if not np.all(np.isfinite(array)):
            raise damaged(f"{name} holds NaN or infinite values")
    return RuntimeWeights(
        config=config,
        activation=activation,
        skeleton=skeleton,
        statistics={name: arrays[f"statistics/{name}"].astype(np.float32) for name in STATISTICS},
        parameters={
            name.removeprefix("parameters/"): arrays[name].astype(np.float32)
            for name in expected
            if name.startswith("parameters/")
        },
    )


def _text(array: np.ndarray | None) -> str | None:
    if array is None or array.shape != () or array.dtype.kind != "U":
        return None
    return str(array)


def read_weights(path: str | os.PathLike) -> RuntimeWeights:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such MotionMAE weights file")
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive")
        with archive:
            arrays = {name: archive[name] for name in archive.files}
    except Exception as error:  # numpy and zipfile raise several kinds for foreign, pickled or truncated files
        raise ValueError(f"{path}: not a readable MotionMAE weights file ({type(error).__name__}: {error})") from None
    return check_arrays(arrays, path)
