"""The one call that fills motion: known keys in, completed motion out.

In-betweening, keyframe infill and prediction are all just a "known" mask
(frames x joints) over a clip. ``fill_motion`` runs a baseline or a model
over it; a model sees the clip, first filled by a cubic curve between the
keys and damped extrapolation beyond them (the guess the model corrects,
:func:`.baselines.first_guess`), in overlapping windows of its own
length, each put in the canonical frame of that guess (:mod:`.framing`), and
the windows are blended where they overlap. Known values come back bit-identical.

This module runs inside Blender, so it imports numpy only; a model is any
object with ``window_length``, ``skeleton`` and
``complete(root_positions, local_quaternions, known)`` on numpy batches.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from . import baselines, framing, rotations
from .skeleton import Motion, Skeleton

BASELINES = {"interpolation": baselines.interpolate_between_keys, "zero_velocity": baselines.zero_velocity}
# models are trained with the facing taken at the last of 10 context frames (BENCHMARK.md)
REFERENCE_FRAME = 9
WINDOWS_PER_BATCH = 32


class FillError(ValueError):
    """The input cannot be filled as asked; the message says why."""


class MotionModel(Protocol):
    window_length: int
    skeleton: Skeleton

    def complete(
        self, root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


WEIGHTS_DIR = Path(__file__).parent / "weights"


def shipped_model_path() -> Path | None:
    """The default model's exported (torch-free) weights, when this install ships them."""
    files = sorted(WEIGHTS_DIR.glob("*.npz")) if WEIGHTS_DIR.is_dir() else []
    return files[0] if files else None


def load_model(path) -> MotionModel:
    """A model file: exported torch-free weights (.npz, what Blender uses) or a torch checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise FillError(f"{path}: no such model file")
    if path.suffix == ".npz":
        from .runtime import load_model as load_runtime_model

        return load_runtime_model(path)
    try:
        from .checkpoint import load_model as load_torch_model
    except ImportError as error:
        raise FillError(f"{path}: a torch checkpoint needs torch ({error}); use exported .npz weights") from error
    return load_torch_model(path)


def fill_motion(motion: Motion, known: np.ndarray, method: str | MotionModel = "interpolation") -> Motion:
    """Completes ``motion`` where ``known`` (T, J) is False."""
    known = np.asarray(known, dtype=bool)
    if known.shape != motion.local_quaternions.shape[:2]:
        raise FillError(f"known mask has shape {known.shape}, the motion has {motion.local_quaternions.shape[:2]}")
    if known.any(axis=1).sum() < 1:
        raise FillError("nothing is keyed: at least one keyed frame is needed")
    if isinstance(method, str):
        if method not in BASELINES:
            raise FillError(f"unknown method {method!r}; choose one of {sorted(BASELINES)} or a model")
        root_positions, local_quaternions = BASELINES[method](motion.root_positions, motion.local_quaternions, known)
    else:
        _check_skeleton(method.skeleton, motion.skeleton)
        root_positions, local_quaternions = _fill_with_model(
            method, motion.root_positions, motion.local_quaternions, known
        )

    local_quaternions = _continuous_signs(local_quaternions, known)
    local_quaternions = np.where(known[..., None], motion.local_quaternions, local_quaternions)
    root_positions = np.where(known[:, :1], motion.root_positions, root_positions)
    return Motion(motion.skeleton, root_positions, local_quaternions, motion.frame_time, motion.name)


def _check_skeleton(model_skeleton: Skeleton, skeleton: Skeleton) -> None:
    if model_skeleton.names != skeleton.names:
        missing = sorted(set(model_skeleton.names) - set(skeleton.names))
        raise FillError(
            f"the motion's skeleton ({skeleton.num_joints} joints) is not the model's ({model_skeleton.num_joints} "
            f"joints); missing joints: {', '.join(missing) or 'none (order differs)'}"
        )


def _window_starts(num_frames: int, window: int) -> np.ndarray:
    if num_frames <= window:
        return np.array([0])
    stride = max(1, window // 4)
    return np.unique(np.append(np.arange(0, num_frames - window + 1, stride), num_frames - window))


def _fill_with_model(model: MotionModel, root_positions, local_quaternions, known):
    num_frames, num_joints = known.shape
    window = model.window_length
    starts = _window_starts(num_frames, window)
    previous_key, next_key = baselines._previous_and_next_keys(known)

    # Short clips are padded to one whole window with unknown frames, thrown away afterwards. The first guess
    # the model corrects is made over the whole (padded) clip, so a window whose gap runs past its edge still
    # sees the key beyond it through the guess, and the padding holds the guess beyond the last keys, as the
    # hidden tail of a training window does.
    padded_frames = max(num_frames, window)
    pad = padded_frames - num_frames
    known_padded = np.concatenate([known, np.zeros((pad, num_joints), dtype=bool)])
    root_padded, quaternions_padded = baselines.first_guess(
        np.concatenate([root_positions, np.repeat(root_positions[-1:], pad, axis=0)]),
        np.concatenate([local_quaternions, np.repeat(local_quaternions[-1:], pad, axis=0)]),
        known_padded,
    )

    frames = starts[:, None] + np.arange(window)  # (K, W)
    window_roots, window_quaternions, window_known = (
        root_padded[frames],
        quaternions_padded[frames],
        known_padded[frames],
    )
    offset, turn = framing.canonical_transform(
        window_roots, window_quaternions[..., 0, :], min(REFERENCE_FRAME, window - 1)
    )
    canonical_roots, canonical_root_rotations = framing.apply_transform(
        window_roots, window_quaternions[..., 0, :], offset, turn
    )
    canonical_quaternions = window_quaternions.copy()
    canonical_quaternions[..., 0, :] = canonical_root_rotations

    filled_roots, filled_quaternions = [], []
    for batch in range(0, len(starts), WINDOWS_PER_BATCH):
        part = slice(batch, batch + WINDOWS_PER_BATCH)
        roots, quaternions = model.complete(canonical_roots[part], canonical_quaternions[part], window_known[part])
        filled_roots.append(roots)
        filled_quaternions.append(quaternions)
    roots = np.concatenate(filled_roots)
    quaternions = np.concatenate(filled_quaternions)
    roots, root_rotations = framing.undo_transform(roots, quaternions[..., 0, :], offset, turn)
    quaternions[..., 0, :] = root_rotations

    # A window helps a frame only if it also holds the keys around it; inside that, trust its centre most.
    position_in_window = np.arange(window)
    taper = np.minimum(position_in_window + 1, window - position_in_window).astype(np.float64)
    weight_sum = np.zeros((padded_frames, num_joints))
    root_sum = np.zeros((padded_frames, 3))
    quaternion_sum = np.zeros((padded_frames, num_joints, 4))
    reference = quaternions_padded
    for k, start in enumerate(starts):
        span = slice(start, start + window)
        end = start + window
        inside = frames[k] < num_frames
        prev_k = previous_key[np.clip(frames[k], 0, num_frames - 1)]
        next_k = next_key[np.clip(frames[k], 0, num_frames - 1)]
        holds_keys = ((prev_k < 0) | (prev_k >= start)) & ((next_k >= num_frames) | (next_k < end)) & inside[:, None]
        weight = holds_keys * taper[:, None]
        aligned = np.where(
            (quaternions[k] * reference[span]).sum(-1, keepdims=True) < 0, -quaternions[k], quaternions[k]
        )
        weight_sum[span] += weight
        quaternion_sum[span] += weight[..., None] * aligned
        root_sum[span] += weight[:, :1] * roots[k]

    unknown = ~known
    uncovered = unknown & (weight_sum[:num_frames] == 0)
    if uncovered.any():
        frame, joint = np.argwhere(uncovered)[0]
        raise FillError(_gap_message(known, frame, joint, model.skeleton.names[joint], window))
    weight_sum = weight_sum[:num_frames]
    filled_quaternions = rotations.normalize_quaternion(
        quaternion_sum[:num_frames] / np.maximum(weight_sum, 1e-12)[..., None]
    )
    filled_roots = root_sum[:num_frames] / np.maximum(weight_sum[:, :1], 1e-12)
    return filled_roots, filled_quaternions


def _gap_message(known, frame, joint, joint_name, window) -> str:
    keyed = np.flatnonzero(known[:, joint])
    before = keyed[keyed < frame]
    after = keyed[keyed > frame]
    first = before[-1] + 1 if len(before) else 0
    last = after[0] - 1 if len(after) else len(known) - 1
    length = last - first + 1
    where = "after the last key" if not len(after) else f"between keys at frames {first - 1} and {last + 1}"
    return (
        f"the gap of {length} frames {where} on joint {joint_name} does not fit the model's window of {window} frames "
        f"(at most {window - 2} frames between two keys, {window - 1} after the last); key a pose inside it"
    )


def _continuous_signs(quaternions: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Flips filled quaternions onto the hemisphere of the frame before them, so
    that per-component interpolation of the written keys takes the short way."""
    result = quaternions.copy()
    for frame in range(1, len(result)):
        flip = (~known[frame]) & ((result[frame] * result[frame - 1]).sum(-1) < 0)
        result[frame, flip] *= -1.0
    return result
