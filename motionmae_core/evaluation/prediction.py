"""Motion prediction: the H36M-PRED protocol (docs/benchmark.md section 3) on the windows of
:mod:`motionmae_core.data.h36m_windows`.

- MPJPE: mean over Mao et al.'s 22 joints of the 3D joint error (mm), from
  forward kinematics with the root zeroed. Their evaluation script averages
  over all 32 joints instead (10 of them constant or duplicated), which
  gives smaller numbers; docs/benchmark.md asks for the 22.
- Euler error: as Martinez et al. 2017 (una-dinosauria/human-motion-
  prediction): each joint's rotation matrix to their Euler angles, root
  zeroed, the dimensions whose ground truth varies (std > 1e-4) over the
  window's predicted frames, per frame the L2 norm of the angle differences.
- Horizons 80, 160, 320, 400, 560, 1000 ms = predicted frames 2, 4, 8, 10,
  14, 25; the mean is over the covered actions, each action weighted alike.

A method has the shape of :mod:`.benchmark`'s: ``method(root_positions (B, T,
3), local_quaternions (B, T, J, 4), known (B, T, J), skeleton) ->
(root_positions, local_quaternions)``; unknown values reach it blanked.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..data import h36m
from ..data.h36m_windows import (
    FRAME_RATE_HZ,
    IDENTITY,
    OBSERVED_FRAMES,
    PREDICTED_FRAMES,
    TEST_SUBJECT,
    TRAIN_SUBJECTS,
    VALIDATION_SUBJECTS,
    H36MTestSet,
    load_h36m_test_set,
    relative_names,
    to_h36m_skeleton,
)
from ..data.windows import (
    MotionWindows,
)
from ..motion import baselines, rotations
from ..motion.skeleton import forward_kinematics_quaternion
from .benchmark import Method, Task, fill_task_batch
from .provenance import provenance_line

HORIZONS_MS = (80, 160, 320, 400, 560, 1000)
METRICS = ("mpjpe", "euler_mae")
METRIC_TITLES = {"mpjpe": "MPJPE (mm)", "euler_mae": "Euler angle error (rad)"}
REFERENCE_METHOD = "zero_velocity"
_MARTINEZ_STD_THRESHOLD = 1e-4


def h36m_joint_positions(local_quaternions: np.ndarray) -> np.ndarray:
    """Local quaternions (..., 32, 4) -> joint positions (..., 32, 3) in mm, root at the origin with
    the identity rotation whatever the input's root (Mao et al.'s zeroed root)."""
    rotations_without_root = local_quaternions.copy()
    rotations_without_root[..., 0, :] = IDENTITY
    root = np.zeros(local_quaternions.shape[:-2] + (3,))
    return forward_kinematics_quaternion(rotations_without_root, root, h36m.h36m_skeleton())[1]


def mpjpe(predicted_positions: np.ndarray, true_positions: np.ndarray, joints=h36m.MPJPE_JOINTS) -> np.ndarray:
    """Positions (N, T, 32, 3) -> (T,): per frame the mean over ``joints`` of the Euclidean error,
    averaged over the N windows."""
    error = np.linalg.norm(predicted_positions[..., joints, :] - true_positions[..., joints, :], axis=-1)
    return error.mean(axis=(0, 2))


def martinez_euler_angles(local_quaternions: np.ndarray) -> np.ndarray:
    """Local quaternions (..., 32, 4) -> (..., 32, 3) the Euler angles Martinez et al.'s ``rotmat2euler``
    gives for each joint's exponential map, root zeroed.

    Their matrices act on row vectors (the transpose of ours). ``rotmat2euler(M)`` returns (a, b, c)
    with ``M.T = Rz(c) Ry(b) Rx(a)``; our matrix is ``M.T``, hence ZYX angles in reverse order.
    """
    angles = rotations.matrix_to_euler_angles(rotations.quaternion_to_matrix(local_quaternions), "ZYX")[..., ::-1]
    angles[..., 0, :] = 0.0
    return angles


def euler_mae(predicted_angles: np.ndarray, true_angles: np.ndarray) -> np.ndarray:
    """Euler angles (N, T, 32, 3) -> (T,): per window the dimensions whose true value varies over the
    window's T frames (std > 1e-4, as Martinez et al.), per frame the L2 norm of the differences
    over them, averaged over the N windows."""
    predicted = predicted_angles.reshape(predicted_angles.shape[:2] + (-1,))
    true = true_angles.reshape(true_angles.shape[:2] + (-1,))
    used = true.std(axis=1, keepdims=True) > _MARTINEZ_STD_THRESHOLD
    return np.sqrt((np.square(predicted - true) * used).sum(axis=-1)).mean(axis=0)


def _horizon_frames() -> np.ndarray:
    """Index into the predicted frames of each horizon: 80 ms is the 2nd frame at 25 Hz."""
    return np.array([ms * FRAME_RATE_HZ // 1000 - 1 for ms in HORIZONS_MS])


def baseline_methods() -> dict[str, Method]:
    return {REFERENCE_METHOD: lambda root, local, known, skeleton: baselines.zero_velocity(root, local, known)}


def with_baselines(methods: dict[str, Method] | None) -> dict[str, Method]:
    all_methods = baseline_methods()
    for name, method in (methods or {}).items():
        if name in all_methods:
            raise ValueError(f"method name {name!r} is taken")
        all_methods[name] = method
    return all_methods


def predict_windows(method: Method, name: str, windows: MotionWindows, task: Task, batch_size: int):
    """Every window's completion by ``method``, (N, T, 3) and (N, T, J, 4)."""
    roots, quaternions = [], []
    for start in range(0, len(windows), batch_size):
        batch_roots, batch_quaternions = fill_task_batch(method, name, windows, task, slice(start, start + batch_size))
        roots.append(batch_roots)
        quaternions.append(batch_quaternions)
    return np.concatenate(roots), np.concatenate(quaternions)


def evaluate_h36m(
    test_set: H36MTestSet, methods: dict[str, Method], batch_size: int = 256, progress: bool = True
) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """Scores per method, action and metric: ``{method: {action: {metric: {horizon_ms: value}}}}``."""
    task = Task("prediction", np.arange(OBSERVED_FRAMES + PREDICTED_FRAMES) < OBSERVED_FRAMES)
    horizons = _horizon_frames()
    scores = {name: {} for name in methods}
    with tqdm(total=len(methods) * len(test_set.windows), desc="H36M-PRED", disable=not progress) as bar:
        for action, windows in test_set.windows.items():
            true = to_h36m_skeleton(windows.local_quaternions[:, OBSERVED_FRAMES:])
            true_positions, true_angles = h36m_joint_positions(true), martinez_euler_angles(true)
            for name, method in methods.items():
                bar.set_postfix_str(f"{name}, {action}")
                _, quaternions = predict_windows(method, name, windows, task, batch_size)
                predicted = to_h36m_skeleton(quaternions[:, OBSERVED_FRAMES:])
                per_frame = {
                    "mpjpe": mpjpe(h36m_joint_positions(predicted), true_positions),
                    "euler_mae": euler_mae(martinez_euler_angles(predicted), true_angles),
                }
                scores[name][action] = {
                    metric: {str(ms): float(values[frame]) for ms, frame in zip(HORIZONS_MS, horizons, strict=True)}
                    for metric, values in per_frame.items()
                }
                bar.update()
    return scores


@dataclass
class H36MResult:
    test_set: H36MTestSet
    per_action: dict[str, dict[str, dict[str, dict[str, float]]]]  # {method: {action: {metric: {ms: value}}}}

    @property
    def scores(self) -> dict[str, dict[str, dict[str, float]]]:
        """{method: {metric: {horizon_ms: mean over the covered actions}}}."""
        return {
            name: {
                metric: {
                    str(ms): float(np.mean([by_action[a][metric][str(ms)] for a in by_action])) for ms in HORIZONS_MS
                }
                for metric in METRICS
            }
            for name, by_action in self.per_action.items()
        }

    def to_json(self) -> dict:
        """The BN2 bench's shape, ``{method: {metric: {horizon_ms: value}}}``, with each method's
        per-action scores under its ``"per_action"`` key."""
        return {name: {**scores, "per_action": self.per_action[name]} for name, scores in self.scores.items()}


def run_h36m_benchmark(
    data_dir: str | os.PathLike,
    methods: dict[str, Method] | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    subject: str = TEST_SUBJECT,
) -> H36MResult:
    """The whole H36M-PRED protocol on ``data_dir`` (the folder holding S1, S5, ...): zero velocity
    followed by ``methods``, on the seeded S5 test windows (or the same sampling on ``subject``, S11
    to choose between models without looking at the test subject)."""
    test_set = load_h36m_test_set(data_dir, subject, cache_dir=cache_dir)
    if not test_set.windows:
        raise ValueError(f"{data_dir}: no {test_set.subject} file to score on")
    return H36MResult(test_set, evaluate_h36m(test_set, with_baselines(methods), progress=progress))


def format_h36m_table(result: H36MResult) -> str:
    """Per method and metric: rows = covered actions and their mean, columns = horizons."""
    test_set = result.test_set
    counts = {action: len(windows) for action, windows in test_set.windows.items()}
    data_dir = Path(test_set.data_dir)
    single = [action for action, windows in test_set.windows.items() if len(np.unique(windows.file_index)) < 2]
    lines = [
        f"H36M-PRED on {test_set.data_dir}",
        f"split: train {', '.join(TRAIN_SUBJECTS)}; validation {', '.join(VALIDATION_SUBJECTS)}; "
        f"test {TEST_SUBJECT}; scored on {test_set.subject}. {FRAME_RATE_HZ} Hz, {OBSERVED_FRAMES} observed frames, "
        f"{PREDICTED_FRAMES} predicted; root translation and rotation zeroed (Mao et al. 2020)",
        f"windows per action: {_counts_text(counts)} (seed {test_set.seed}, Mao et al.'s sampling)",
        f"actions covered: {len(test_set.actions)} of {len(h36m.ACTIONS)}; "
        f"not covered: {', '.join(test_set.uncovered_actions) or 'none'}; "
        f"one sub-sequence only: {', '.join(single) or 'none'}",
        f"missing files: {', '.join(relative_names(test_set.missing, data_dir)) or 'none'}",
        f"MPJPE over {len(h36m.MPJPE_JOINTS)} joints; Euler error as Martinez et al. 2017",
        provenance_line(),
    ]
    means = result.scores
    reference = means.get(REFERENCE_METHOD)
    width = max(len(label) for label in [*test_set.actions, "mean", f"/ {REFERENCE_METHOD}"])
    header = " ".join(f"{ms:>7}" for ms in HORIZONS_MS)
    decimals = {"mpjpe": 1, "euler_mae": 3}
    for metric in METRICS:
        for name, by_action in result.per_action.items():
            lines += ["", f"{METRIC_TITLES[metric]}, {name}", f"{'ms':<{width}} | {header}"]
            rows = [(action, by_action[action][metric]) for action in test_set.actions]
            rows.append(("mean", means[name][metric]))
            for label, values in rows:
                cells = " ".join(f"{values[str(ms)]:>7.{decimals[metric]}f}" for ms in HORIZONS_MS)
                lines.append(f"{label:<{width}} | {cells}")
            if reference is not None and name != REFERENCE_METHOD:
                ratios = " ".join(
                    f"{means[name][metric][str(ms)] / reference[metric][str(ms)]:>7.2f}" for ms in HORIZONS_MS
                )
                lines.append(f"{'/ ' + REFERENCE_METHOD:<{width}} | {ratios}")
    return "\n".join(lines)


def _counts_text(counts: dict[str, int]) -> str:
    if len(set(counts.values())) == 1:
        return f"{next(iter(counts.values()))} for each covered action"
    return ", ".join(f"{action} {count}" for action, count in counts.items())
