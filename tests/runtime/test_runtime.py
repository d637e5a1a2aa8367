"""The torch-free runtime: export a checkpoint, load it without torch, fill real windows as the torch model does."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor

import click
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from torch import nn

import build_addon
from motionmae_core import runtime
from motionmae_core.data import windows
from motionmae_core.model import MotionMAE, PeriodicAutoencoder, export, masking, model_config
from motionmae_core.model.checkpoint import load_model, save_checkpoint
from motionmae_core.model.config import ATTENTION_KINDS, DECODERS, MODEL_SIZES, ModelConfig
from motionmae_core.model.motionmae import FEATURES_PER_TOKEN, FeatureStatistics
from motionmae_core.motion import bvh, engine
from motionmae_core.runtime import layers, network, weights
from tests.model.test_model import make_skeleton

# test-split clips (numbers divisible by 5) of several kinds of motion: 6 + 2 + 4 + 1 windows of 65 frames
BANDAI_TEST_CLIPS = (
    "dataset-2_walk_normal_005.bvh",
    "dataset-2_walk-turn-left_normal_005.bvh",
    "dataset-2_wave-both-hands_normal_005.bvh",
    "dataset-2_run_normal_010.bvh",
)
ROTATION_TOLERANCE = 1e-4  # quaternion components
ROOT_TOLERANCE = 1e-2  # centimetres: float32 rounding of roots metres away, amplified by the de-normalisation


@pytest.fixture(scope="module")
def real_windows(bandai_dir, tmp_path_factory) -> windows.MotionWindows:
    data = tmp_path_factory.mktemp("bandai")
    for name in BANDAI_TEST_CLIPS:
        (data / name).symlink_to(bandai_dir / name)
    return windows.load_windows(data, "test", 65, 40, cache_dir=tmp_path_factory.mktemp("cache"), progress=False)


def real_model(motion: windows.MotionWindows, size="tiny", **changes) -> MotionMAE:
    """A model with the real windows' feature statistics and every parameter moved away from its
    initial value (LayerNorm starts as the identity, which would hide a weight / bias mix-up)."""
    torch.manual_seed(0)
    model = MotionMAE(model_config(size, **changes), motion.skeleton).eval()
    root = torch.from_numpy(motion.root_positions.astype(np.float32))
    quaternions = torch.from_numpy(motion.local_quaternions.astype(np.float32))
    rotation_6d, positions = model.motion_features(root, quaternions)
    model.set_statistics(FeatureStatistics.of([(positions, rotation_6d)]))
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.2 * torch.randn(parameter.shape, generator=generator))
    return model


def exported(model: MotionMAE, tmp_path):
    """The model saved as a checkpoint and exported: (torch model loaded back, runtime model, .npz path)."""
    checkpoint = save_checkpoint(tmp_path / "model.pt", model.config, model.skeleton, {"stage": "finetune"}, model)
    npz = export.export_runtime_weights(checkpoint, tmp_path / "model.npz")
    return load_model(checkpoint), runtime.load_model(npz), npz


def known_masks(num_windows: int, num_joints: int) -> dict[str, np.ndarray]:
    generator = torch.Generator().manual_seed(3)
    return {
        "in-betweening": masking.inbetweening_mask(num_windows, 65, num_joints, generator=generator).numpy(),
        "keyframes": masking.keyframe_mask(num_windows, 65, num_joints, generator=generator).numpy(),
    }


def assert_runtime_matches_torch(torch_model, runtime_model, motion: windows.MotionWindows):
    for name, known in known_masks(len(motion), motion.skeleton.num_joints).items():
        expected_root, expected = torch_model.complete(motion.root_positions, motion.local_quaternions, known)
        root, quaternions = runtime_model.complete(motion.root_positions, motion.local_quaternions, known)
        assert quaternions.dtype == np.float64 and root.dtype == np.float64  # the input's dtype, as torch
        rotation_error = np.abs(quaternions - expected).max()
        root_error = np.abs(root - expected_root).max()
        assert rotation_error <= ROTATION_TOLERANCE, f"{name}: quaternions differ by {rotation_error:.3g}"
        assert root_error <= ROOT_TOLERANCE, f"{name}: root positions differ by {root_error:.3g}"
        assert np.array_equal(quaternions[known], motion.local_quaternions[known])
        assert np.array_equal(root[known[..., 0]], motion.root_positions[known[..., 0]])
        # the hidden tokens really were filled, not copied
        assert np.abs(quaternions[~known] - motion.local_quaternions[~known]).max() > 0.1


@pytest.mark.real_data
@pytest.mark.parametrize("attention", ATTENTION_KINDS)
@pytest.mark.parametrize("decoder", DECODERS)
def test_tiny_runtime_equals_torch_on_real_windows(real_windows, tmp_path, decoder, attention):
    model = real_model(real_windows, decoder=decoder, attention=attention)
    torch_model, runtime_model, _ = exported(model, tmp_path)
    assert runtime_model.window_length == 65
    assert runtime_model.skeleton.names == real_windows.skeleton.names
    np.testing.assert_array_equal(runtime_model.skeleton.offsets, real_windows.skeleton.offsets)
    np.testing.assert_array_equal(runtime_model.rotation_mean, model.rotation_mean.numpy())
    assert runtime_model.position_mean.shape == (real_windows.skeleton.num_joints, 3)
    assert_runtime_matches_torch(torch_model, runtime_model, real_windows)


@pytest.mark.real_data
def test_small_runtime_equals_torch_on_real_windows(real_windows, tmp_path):
    model = real_model(real_windows, size="small")
    assert_runtime_matches_torch(*exported(model, tmp_path)[:2], real_windows)


@pytest.mark.real_data
def test_exact_gelu_networks_run_too(real_windows, tmp_path):
    """A network built with nn.GELU()'s erf form is exported as such and reproduced."""
    model = real_model(real_windows, decoder="K")
    for module in model.modules():
        for name, child in module.named_children():
            if isinstance(child, nn.GELU):
                setattr(module, name, nn.GELU())
    arrays = export.runtime_arrays(model)
    assert str(arrays["activation"]) == "gelu_erf"
    assert_runtime_matches_torch(model, runtime.model_from_arrays(arrays), real_windows)


def test_the_runtime_knows_every_model_the_configs_make():
    """The runtime repeats the model's names (it cannot import them: torch); they must agree."""
    assert weights.ATTENTION_KINDS == ATTENTION_KINDS and weights.DECODERS == DECODERS
    assert weights.FEATURES_PER_TOKEN == FEATURES_PER_TOKEN
    assert set(weights.CONFIG_SETTINGS) == {field.name for field in dataclasses.fields(ModelConfig)}
    skeleton = make_skeleton()
    for size in MODEL_SIZES:
        for decoder in DECODERS:
            for attention in ATTENTION_KINDS:
                config = model_config(size, decoder=decoder, attention=attention)
                state = MotionMAE(config, skeleton).state_dict()
                network = weights.NetworkConfig.from_json(json.dumps(config.to_dict()))
                assert weights.parameter_shapes(network, skeleton.num_joints) == {
                    name: tuple(value.shape) for name, value in state.items()
                }, (size, decoder, attention)


def test_erf_is_accurate_to_float32():
    x = np.linspace(-6.0, 6.0, 100_001)
    assert np.abs(layers.erf(x) - np.vectorize(math.erf)(x)).max() < 2e-7
    assert layers.erf(x.astype(np.float32)).dtype == np.float32


def test_gelu_through_exp_equals_the_tanh_form_everywhere():
    x = np.concatenate([np.linspace(-12.0, 12.0, 20_001), [-1e4, -100.0, 100.0, 1e4]])
    expected = 0.5 * x * (1.0 + np.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x**3)))
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # exp overflows by design, silently
        actual = layers.gelu_tanh(x.astype(np.float32))
    assert actual.dtype == np.float32 and np.isfinite(actual).all()
    assert np.abs(actual - expected).max() <= 2e-6 * np.maximum(1.0, np.abs(expected)).max()
    assert np.all(np.abs(actual - expected) <= 1e-6 * np.maximum(1.0, np.abs(expected)))


def reference_attention(attention_parameters, name, tokens, heads):
    """softmax(q k^T / sqrt(d)) v over axis 1 of (N, L, F), in float64, from the torch layout of the weights."""

    def linear(part, x):
        return (
            x @ attention_parameters[f"{name}.{part}.weight"].T.astype(np.float64)
            + attention_parameters[f"{name}.{part}.bias"]
        )

    n, length, width = tokens.shape
    size = width // heads
    q, k, v = (linear(part, tokens).reshape(n, length, heads, size).transpose(0, 2, 1, 3) for part in "qkv")
    scores = q @ k.transpose(0, 1, 3, 2) / math.sqrt(size)
    scores = np.exp(scores - scores.max(-1, keepdims=True))
    weights = scores / scores.sum(-1, keepdims=True)
    return linear("o", (weights @ v).transpose(0, 2, 1, 3).reshape(n, length, width))


@pytest.mark.parametrize("scale", (1.0, 40.0))  # 40: scores far past exp's float32 range, softmax redone stably
def test_attention_along_either_axis_equals_softmax_attention(scale):
    rng = np.random.default_rng(0)
    width, heads = 16, 2
    parameters = {}
    for part in "qkvo":
        parameters[f"a.{part}.weight"] = (rng.standard_normal((width, width)) / 4).astype(np.float32)
        parameters[f"a.{part}.bias"] = (rng.standard_normal(width) / 4).astype(np.float32)
    parameters["a.q.weight"] *= np.float32(scale)
    renamed = {
        name.replace(".q.", ".query.").replace(".k.", ".key.").replace(".v.", ".value.").replace(".o.", ".output."): a
        for name, a in parameters.items()
    }
    attention = layers.Attention(renamed, "a", heads)
    tokens = rng.standard_normal((2, 7, 5, width)).astype(np.float32)  # (B, X, Y, F)
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # an overflow is redone, silently
        over_x = attention(tokens, axis=1)
        over_y = attention(tokens, axis=2)
    expected_x = reference_attention(parameters, "a", tokens.transpose(0, 2, 1, 3).reshape(10, 7, width), heads)
    expected_y = reference_attention(parameters, "a", tokens.reshape(14, 5, width), heads)
    tolerance = 1e-4 * scale
    assert np.abs(over_x - expected_x.reshape(2, 5, 7, width).transpose(0, 2, 1, 3)).max() < tolerance
    assert np.abs(over_y - expected_y.reshape(2, 7, 5, width)).max() < tolerance


@pytest.mark.real_data
def test_a_batch_fills_as_its_windows_one_by_one(real_windows, tmp_path):
    """Windows go through the network a few at a time (network.WINDOWS_PER_PASS): none sees another."""
    model = runtime.model_from_arrays(export.runtime_arrays(real_model(real_windows, attention="joint")))
    known = known_masks(len(real_windows), real_windows.skeleton.num_joints)["keyframes"][:5]
    root, quaternions = real_windows.root_positions[:5], real_windows.local_quaternions[:5]
    together = model.complete(root, quaternions, known)
    for index in range(5):
        alone = model.complete(root[index : index + 1], quaternions[index : index + 1], known[index : index + 1])
        # float32 matrix products of other shapes round differently (more so with several BLAS threads)
        assert np.abs(alone[1][0] - together[1][index]).max() < 1e-5
        assert np.abs(alone[0][0] - together[0][index]).max() < 1e-3


def test_scratch_memory_is_kept_per_thread_and_grows_to_the_largest_shape():
    first = layers.scratch("test", (2, 3))
    first[:] = 1.0
    assert layers.scratch("test", (3, 2)).base is first.base  # the same memory, another shape
    larger = layers.scratch("test", (4, 5))
    assert larger.shape == (4, 5) and larger.dtype == np.float32 and larger.base is not first.base
    assert layers.scratch("test", (2, 3)).base is larger.base
    with ThreadPoolExecutor(1) as pool:
        assert pool.submit(layers.scratch, "test", (2, 3)).result().base is not larger.base


@pytest.mark.real_data
def test_windows_fill_the_same_whatever_came_before(real_windows):
    """Scratch memory kept between calls (layers.scratch) carries nothing from one call into the next."""
    model = runtime.model_from_arrays(export.runtime_arrays(real_model(real_windows)))
    known = known_masks(len(real_windows), real_windows.skeleton.num_joints)["keyframes"][:3]
    root, quaternions = real_windows.root_positions[:3], real_windows.local_quaternions[:3]
    first = model.complete(root[:1], quaternions[:1], known[:1])
    model.complete(root[1:3, :40], quaternions[1:3, :40], known[1:3, :40])
    again = model.complete(root[:1], quaternions[:1], known[:1])
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])


@pytest.mark.real_data
def test_passes_side_by_side_fill_as_one_after_another(real_windows, monkeypatch):
    """The passes of a batch run on a thread per core, each with a one-threaded BLAS; without
    threadpoolctl (a Blender where the extension's wheel is missing) they run in turn, to the same values."""
    assert network.ThreadpoolController is not None  # a dependency, and a wheel of the extension
    model = runtime.model_from_arrays(export.runtime_arrays(real_model(real_windows)))
    known = known_masks(len(real_windows), real_windows.skeleton.num_joints)["keyframes"][:8]
    root, quaternions = real_windows.root_positions[:8], real_windows.local_quaternions[:8]
    monkeypatch.setattr(network, "_cores", lambda: 2)
    side_by_side = model.complete(root, quaternions, known)
    monkeypatch.setattr(network, "ThreadpoolController", None)
    in_turn = model.complete(root, quaternions, known)
    assert np.abs(side_by_side[1] - in_turn[1]).max() < 1e-5
    assert np.abs(side_by_side[0] - in_turn[0]).max() < 1e-3


@pytest.mark.real_data
def test_shorter_windows_and_bad_shapes(real_windows, tmp_path):
    model = real_model(real_windows)
    runtime_model = runtime.model_from_arrays(export.runtime_arrays(model))
    root = real_windows.root_positions[:2, :30].astype(np.float32)
    quaternions = real_windows.local_quaternions[:2, :30].astype(np.float32)
    known = known_masks(2, real_windows.skeleton.num_joints)["keyframes"][:, :30]
    expected = model.complete(root, quaternions, known)
    actual = runtime_model.complete(root, quaternions, known)
    assert actual[1].dtype == np.float32
    assert np.abs(actual[1] - expected[1]).max() <= ROTATION_TOLERANCE
    with pytest.raises(ValueError, match="longer than the model's 65"):
        runtime_model.complete(*(np.concatenate([a, a, a], axis=1) for a in (root, quaternions, known)))
    with pytest.raises(ValueError, match="complete\\(\\) wants"):
        runtime_model.complete(root, quaternions[:, :, :5], known)


@pytest.mark.real_data
def test_engine_fill_with_the_runtime_equals_the_torch_model(bandai_dir, real_windows, tmp_path):
    model = real_model(real_windows, decoder="K+P")
    torch_model, runtime_model, npz = exported(model, tmp_path)
    motion = bvh.read_bvh(bandai_dir / BANDAI_TEST_CLIPS[0])  # 267 frames: overlapping windows
    known = np.zeros(motion.local_quaternions.shape[:2], dtype=bool)
    known[:10] = True
    known[::10] = True
    known[45:50, 5:9] = True  # a partial key: an arm
    expected = engine.fill_motion(motion, known, torch_model)
    actual = engine.fill_motion(motion, known, runtime.load_model(npz))
    assert np.abs(actual.local_quaternions - expected.local_quaternions).max() <= ROTATION_TOLERANCE
    assert np.abs(actual.root_positions - expected.root_positions).max() <= ROOT_TOLERANCE
    assert np.array_equal(actual.local_quaternions[known], motion.local_quaternions[known])


def test_the_runtime_never_imports_torch(tmp_path):
    """In a fresh interpreter where importing torch fails, as in Blender: load and fill."""
    skeleton = make_skeleton()
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), skeleton).eval()
    npz = tmp_path / "model.npz"
    np.savez(npz, **export.runtime_arrays(model))
    script = f"""
import sys
sys.modules["torch"] = None  # any import of torch now raises ImportError
import numpy as np
import motionmae_core.runtime
from motionmae_core.motion import engine
from motionmae_core.motion.skeleton import Motion
model = motionmae_core.runtime.load_model({str(npz)!r})
known = np.zeros((1, 65, {skeleton.num_joints}), dtype=bool)
known[:, :10] = known[:, -1] = True
quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (1, 65, {skeleton.num_joints}, 1))
root, filled = model.complete(np.zeros((1, 65, 3)), quaternions, known)
assert np.isfinite(filled).all() and filled.shape == quaternions.shape
motion = Motion(model.skeleton, np.zeros((100, 3)), np.tile(quaternions[0, :1], (100, 1, 1)), 1 / 30)
keys = (np.arange(100) % 10 == 0)[:, None].repeat({skeleton.num_joints}, axis=1)
assert np.isfinite(engine.fill_motion(motion, keys, model).local_quaternions).all()
print(sorted(name for name in sys.modules if name.startswith("torch")))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "['torch']"  # only the blocker placed above


INSIDE_BLENDER = """
import importlib, sys
sys.modules["torch"] = None  # Blender has no torch
import bpy
import numpy as np

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
core = importlib.import_module("bl_ext.user_default.motionmae.core")
model = core.runtime.load_model(sys.argv[2])
window = np.load(sys.argv[3])
root, quaternions = model.complete(window["root"], window["quaternions"], window["known"])
np.savez(sys.argv[4], root=root, quaternions=quaternions, module=np.array(type(model).__module__))
"""


@pytest.mark.real_data
@pytest.mark.blender
def test_the_runtime_inside_the_installed_extension_equals_torch(bpy_module, real_windows, tmp_path):
    model = real_model(real_windows, decoder="K+P")
    npz = tmp_path / "model.npz"
    np.savez(npz, **export.runtime_arrays(model))
    known = known_masks(len(real_windows), real_windows.skeleton.num_joints)["keyframes"]
    np.savez(tmp_path / "window.npz", root=real_windows.root_positions, quaternions=real_windows.local_quaternions,
             known=known)  # fmt: skip
    archive = build_addon.build(tmp_path / "dist")
    result = subprocess.run(
        [sys.executable, "-c", INSIDE_BLENDER, str(archive), str(npz), str(tmp_path / "window.npz"),
         str(tmp_path / "filled.npz")],
        env={**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "blender-user")},
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    filled = np.load(tmp_path / "filled.npz")
    assert str(filled["module"]).startswith("bl_ext.user_default.motionmae.motionmae_core.runtime")  # the vendored copy
    expected_root, expected = model.complete(real_windows.root_positions, real_windows.local_quaternions, known)
    assert np.abs(filled["quaternions"] - expected).max() <= ROTATION_TOLERANCE
    assert np.abs(filled["root"] - expected_root).max() <= ROOT_TOLERANCE


# ----- damaged or foreign files -----
@pytest.fixture(scope="module")
def good_arrays():
    torch.manual_seed(0)
    return export.runtime_arrays(MotionMAE(model_config("tiny", decoder="B"), make_skeleton()))


def _changed(arrays, **changes):
    result = dict(arrays)
    for name, value in changes.items():
        name = name.replace("__", "/")
        if value is None:
            del result[name]
        else:
            result[name] = value
    return result


DAMAGES = {
    "wrong format": (lambda a: _changed(a, format=np.array("something-else")), "not a MotionMAE weights file"),
    "no format": (lambda a: _changed(a, format=None), "not a MotionMAE weights file"),
    "newer version": (lambda a: _changed(a, version=np.array(4)), "version 4; this program reads version 3"),
    "older version": (lambda a: _changed(a, version=np.array(2)), "version 2, trained for an older first guess"),
    "missing parameter": (
        lambda a: _changed(a, **{"parameters__blocks.0.mlp.0.weight": None}),
        "missing 1 arrays: parameters/blocks.0.mlp.0.weight",
    ),
    "missing statistics": (lambda a: _changed(a, statistics__rotation_std=None), "statistics/rotation_std"),
    "wrong shape": (
        lambda a: _changed(a, **{"parameters__norm.weight": np.ones(7, np.float32)}),
        "parameters/norm.weight is float32 \\(7,\\), expected float \\(32,\\)",
    ),
    "unknown parameter": (
        lambda a: _changed(a, **{"parameters__extra.weight": np.ones(3, np.float32)}),
        "does not know: parameters/extra.weight",
    ),
    "bad config": (lambda a: _changed(a, config=np.array("{not json")), "bad config"),
    "unknown setting": (
        lambda a: _changed(a, config=np.array(json.dumps({**json.loads(str(a["config"])), "dropout": 0.1}))),
        "unknown settings \\['dropout'\\]",
    ),
    "bad skeleton": (lambda a: _changed(a, **{"skeleton__parents": np.zeros(21, np.int64)}), "bad skeleton"),
    "not finite": (
        lambda a: _changed(a, **{"parameters__mask_embedding": np.full(32, np.nan, np.float32)}),
        "NaN",
    ),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_damaged_files_are_refused_with_their_name(tmp_path, good_arrays, damage):
    change, message = DAMAGES[damage]
    path = tmp_path / "model.npz"
    np.savez(path, **change(good_arrays))
    with pytest.raises(ValueError, match=message) as error:
        runtime.load_model(path)
    assert str(path) in str(error.value)


def test_foreign_and_truncated_files_are_refused(tmp_path, good_arrays):
    path = tmp_path / "model.npz"
    np.savez(path, **good_arrays)
    runtime.load_model(path)  # the undamaged file loads

    cases = {"missing.npz": None, "text.npz": b"not an archive at all\n", "truncated.npz": path.read_bytes()[:5000]}
    for name, content in cases.items():
        target = tmp_path / name
        if content is not None:
            target.write_bytes(content)
        with pytest.raises(ValueError, match="no such|not a readable") as error:
            runtime.load_model(target)
        assert str(target) in str(error.value)

    array_file = tmp_path / "array.npz"
    with open(array_file, "wb") as file:
        np.save(file, np.zeros(3))
    with pytest.raises(ValueError, match="a single array"):
        runtime.load_model(array_file)

    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **{**good_arrays, "config": np.array([{"code": "runs"}], dtype=object)})
    with pytest.raises(ValueError, match="not a readable.*pickle"):
        runtime.load_model(pickled)


def test_exported_file_holds_plain_float32_arrays_only(tmp_path):
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), make_skeleton()).eval()
    checkpoint = save_checkpoint(tmp_path / "model.pt", model.config, model.skeleton, {"stage": "finetune"}, model)
    npz = export.export_runtime_weights(checkpoint, tmp_path / "out" / "model.npz")
    with zipfile.ZipFile(npz) as archive:
        assert all(name.endswith(".npy") for name in archive.namelist())
    with np.load(npz, allow_pickle=False) as arrays:
        assert str(arrays["format"]) == runtime.FORMAT and int(arrays["version"]) == runtime.VERSION
        assert json.loads(str(arrays["config"])) == model.config.to_dict()
        assert str(arrays["activation"]) == "gelu_tanh"
        parameters = {name for name in arrays.files if name.startswith("parameters/")}
        assert parameters == {f"parameters/{name}" for name in model.state_dict()}
        assert all(arrays[name].dtype == np.float32 for name in parameters)
        assert list(arrays["skeleton/names"]) == list(model.skeleton.names)
    assert [path.name for path in npz.parent.iterdir()] == ["model.npz"]  # no temporary file left


def test_export_refuses_what_the_runtime_cannot_reproduce(tmp_path):
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), make_skeleton()).eval()
    model.norm.eps = 1e-6
    with pytest.raises(ValueError, match="eps"):
        export.runtime_arrays(model)
    model.norm.eps = layers.LAYER_NORM_EPS

    with torch.no_grad():  # untrained, the decoder's output layers are zero and would hide any difference
        for parameter in model.parameters():
            parameter.add_(0.1 * torch.randn(parameter.shape))
    arrays = export.runtime_arrays(model)
    arrays["parameters/norm.bias"] = arrays["parameters/norm.bias"] + 0.5  # a runtime that computes otherwise
    with pytest.raises(ValueError, match="does not reproduce"):
        export.check_runtime_matches(model, runtime.model_from_arrays(arrays))
    assert export.check_runtime_matches(model, runtime.model_from_arrays(export.runtime_arrays(model))) < 1e-5


def test_export_command(tmp_path):
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), make_skeleton()).eval()
    checkpoint = save_checkpoint(tmp_path / "model.pt", model.config, model.skeleton, {"stage": "finetune"}, model)
    phase_only = save_checkpoint(
        tmp_path / "pae.pt", model.config, model.skeleton, {"stage": "pae"},
        phase_model=PeriodicAutoencoder(model.skeleton.num_joints, model.config.phase),
    )  # fmt: skip
    group = click.Group()
    export.add_export_command(group)
    runner = CliRunner()

    result = runner.invoke(group, ["export", str(checkpoint), str(tmp_path / "model.npz")])
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and runtime.load_model(tmp_path / "model.npz").window_length == 65

    for arguments, message in (
        ([checkpoint, tmp_path / "model.bin"], "must end in .npz"),
        ([phase_only, tmp_path / "pae.npz"], "holds no model weights"),
        ([tmp_path / "model.npz", tmp_path / "again.npz"], "not a readable MotionMAE checkpoint"),
    ):
        result = runner.invoke(group, ["export", *map(str, arguments)])
        assert result.exit_code != 0 and message in result.output, result.output
