"""Prediction on the Bandai-Namco-2 test windows ("BN2-PRED", docs/benchmark.md section 3): frames 0-9
known, the rest predicted, as Predict Continuation does in the add-on."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from ..data.windows import (
    EVALUATION_OFFSET,
    EVALUATION_WINDOW,
    MotionWindows,
    load_windows,
)
from ..motion import framing
from ..motion.framing import CONTEXT_FRAMES
from ..motion.skeleton import forward_kinematics_quaternion
from .benchmark import Method, Task
from .prediction import REFERENCE_METHOD, predict_windows, with_baselines
from .provenance import provenance_line

BN2_PREDICTED_FRAMES = (10, 20, 30)  # reported frames after the 10 known ones


@dataclass
class BN2PredictionResult:
    data_dir: str
    num_windows: int
    scores: dict[str, dict[str, dict[str, float]]]  # {method: {"mpjpe": {predicted frames: value}}}


def evaluate_bn2_prediction(
    windows: MotionWindows, methods: dict[str, Method], batch_size: int = 256, progress: bool = True
) -> dict[str, dict[str, dict[str, float]]]:
    """Frames 0..9 of every window known, the rest predicted: ``{method: {"mpjpe": {n: value}}}``, the
    mean over joints and windows of the global joint position error at the n-th predicted frame."""
    if windows.window < CONTEXT_FRAMES + max(BN2_PREDICTED_FRAMES):
        raise ValueError(f"windows of {windows.window} frames are too short to predict {max(BN2_PREDICTED_FRAMES)}")
    known_frames = np.arange(windows.window) < CONTEXT_FRAMES
    windows = _centred_on_known_frames(windows, known_frames)
    task = Task("prediction", known_frames)
    frames = CONTEXT_FRAMES - 1 + np.array(BN2_PREDICTED_FRAMES)
    true_positions = windows.global_positions[:, frames]
    scores = {}
    for name, method in tqdm(methods.items(), desc="BN2 prediction", disable=not progress):
        roots, quaternions = predict_windows(method, name, windows, task, batch_size)
        positions = forward_kinematics_quaternion(quaternions[:, frames], roots[:, frames], windows.skeleton)[1]
        error = np.linalg.norm(positions - true_positions, axis=-1).mean(axis=(0, 2))
        scores[name] = {"mpjpe": {str(n): float(e) for n, e in zip(BN2_PREDICTED_FRAMES, error, strict=True)}}
    return scores


def _centred_on_known_frames(windows: MotionWindows, known_frames: np.ndarray) -> MotionWindows:
    """The prepared windows are centred on the mean root over all their frames, which would tell a
    predictor where the motion goes; centre them on the known frames instead (the facing at frame 9
    is already +X, so only the translation changes)."""
    root_rotations = windows.local_quaternions[..., 0, :]
    offset, turn = framing.canonical_transform(
        windows.root_positions,
        root_rotations,
        CONTEXT_FRAMES - 1,
        np.broadcast_to(known_frames, root_rotations.shape[:2]),
    )
    root_positions, root_rotations = framing.apply_transform(windows.root_positions, root_rotations, offset, turn)
    local_quaternions = windows.local_quaternions.copy()
    local_quaternions[..., 0, :] = root_rotations
    return replace(windows, root_positions=root_positions, local_quaternions=local_quaternions)


def run_bn2_prediction(
    data_dir: str | os.PathLike,
    methods: dict[str, Method] | None = None,
    dataset: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> BN2PredictionResult:
    """Prediction on the BN2 (or LAFAN1) test windows (65 frames, offset 40): zero velocity and ``methods``."""
    windows = load_windows(data_dir, "test", EVALUATION_WINDOW, EVALUATION_OFFSET, dataset, cache_dir, progress)
    scores = evaluate_bn2_prediction(windows, with_baselines(methods), progress=progress)
    return BN2PredictionResult(str(data_dir), len(windows), scores)


def format_bn2_prediction_table(result: BN2PredictionResult) -> str:
    names = list(result.scores)
    width = max(len(name) for name in names)
    columns = [f"n={n}" for n in BN2_PREDICTED_FRAMES]
    reference = result.scores.get(REFERENCE_METHOD, {}).get("mpjpe", {})
    lines = [
        f"Prediction on {result.data_dir}",
        f"split test: {result.num_windows} windows of {EVALUATION_WINDOW} frames (offset {EVALUATION_OFFSET}); "
        f"frames 0-{CONTEXT_FRAMES - 1} known, the rest predicted; centred on the known frames",
        provenance_line(),
        "",
        f"{'MPJPE':<{width}} | {' '.join(f'{c:>8}' for c in columns)} | "
        f"{' '.join(f'{c:>6}' for c in columns)} (/ {REFERENCE_METHOD}); n-th predicted frame, data units",
    ]
    for name in names:
        values = [result.scores[name]["mpjpe"][str(n)] for n in BN2_PREDICTED_FRAMES]
        ratios = [
            v / reference[str(n)] if reference else float("nan")
            for v, n in zip(values, BN2_PREDICTED_FRAMES, strict=True)
        ]
        lines.append(
            f"{name:<{width}} | {' '.join(f'{v:>8.3f}' for v in values)} | {' '.join(f'{r:>6.2f}' for r in ratios)}"
        )
    return "\n".join(lines)
