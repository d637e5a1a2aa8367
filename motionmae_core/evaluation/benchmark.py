"""The BN2-MIB and BN2-KEYS protocols (docs/benchmark.md sections 1 and 2).

Both score fill-in methods on the prepared test windows (65 frames, offset
40). A protocol is a list of tasks; a task gives every method the same
known frames (all joints) of the first ``num_frames`` frames of each window,
and the metrics are taken over the frames it did not give.

A method is any callable

    method(root_positions (B, T, 3), local_quaternions (B, T, J, 4),
           known (B, T, J) bool, skeleton) -> (root_positions, local_quaternions)

on a batch of windows in the canonical frame. Unknown values reach it
blanked (zero root position, identity rotation), so no method can peek at
the ground truth; what it returns at unknown frames is scored.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from ..data.windows import (
    EVALUATION_OFFSET,
    EVALUATION_WINDOW,
    MotionWindows,
    PositionStatistics,
    dataset_of,
    l2p_statistics,
    load_windows,
)
from ..motion import baselines
from ..motion.framing import CONTEXT_FRAMES
from ..motion.skeleton import Motion, Skeleton, forward_kinematics_quaternion
from . import metrics
from .provenance import provenance_line

Method = Callable[[np.ndarray, np.ndarray, np.ndarray, Skeleton], tuple[np.ndarray, np.ndarray]]

METRICS = ("l2q", "l2p", "npss")
TRANSITION_LENGTHS = (5, 15, 30, 45)
KEY_SPACINGS = (5, 10, 20)
REFERENCE_METHOD = "interpolation"


@dataclass(frozen=True)
class Task:
    label: str  # the results key: the transition length or the key spacing
    known_frames: np.ndarray  # (num_frames,) bool; every joint of these frames is given

    @property
    def num_frames(self) -> int:
        return len(self.known_frames)


def in_betweening_tasks(transition_lengths=TRANSITION_LENGTHS) -> list[Task]:
    """BN2-MIB: frames 0..9 known, n transition frames generated, frame 10+n the target."""
    tasks = []
    for length in transition_lengths:
        known = np.zeros(CONTEXT_FRAMES + length + 1, dtype=bool)
        known[:CONTEXT_FRAMES] = known[-1] = True
        tasks.append(Task(str(length), known))
    return tasks


def keyframe_tasks(key_spacings=KEY_SPACINGS, window: int = EVALUATION_WINDOW) -> list[Task]:
    """BN2-KEYS: every k-th frame known, and the window's last frame."""
    tasks = []
    for spacing in key_spacings:
        known = np.zeros(window, dtype=bool)
        known[::spacing] = known[-1] = True
        tasks.append(Task(str(spacing), known))
    return tasks


PROTOCOLS = {"mib": in_betweening_tasks, "keys": keyframe_tasks}
PROTOCOL_TITLES = {"mib": "MIB", "keys": "KEYS"}
DATASET_TITLES = {"bandai": "BN2", "bandai1": "BN1", "lafan1": "LAFAN1"}


def baseline_methods() -> dict[str, Method]:
    return {
        "zero_velocity": lambda root, local, known, skeleton: baselines.zero_velocity(root, local, known),
        "interpolation": lambda root, local, known, skeleton: baselines.interpolate_between_keys(root, local, known),
    }


def first_guess_method() -> Method:
    """The engine's first guess alone (the cubic through the keys that a model corrects)."""
    return lambda root, local, known, skeleton: baselines.first_guess(root, local, known)


def engine_method(model, frame_time: float = 1 / 30) -> Method:
    """A method that fills each window through the engine, as the add-on does."""
    from ..motion import engine

    def fill(root_positions, local_quaternions, known, skeleton):
        filled_roots, filled_rotations = [], []
        for root, local, mask in zip(root_positions, local_quaternions, known, strict=True):
            motion = engine.fill_motion(Motion(skeleton, root, local, frame_time), mask, method=model)
            filled_roots.append(motion.root_positions)
            filled_rotations.append(motion.local_quaternions)
        return np.stack(filled_roots), np.stack(filled_rotations)

    return fill


@dataclass
class BenchmarkResult:
    protocol: str
    dataset: str
    data_dir: str
    num_windows: int
    num_statistics_windows: int
    scores: dict[str, dict[str, dict[str, float]]]  # {method: {metric: {label: value}}}

    @property
    def title(self) -> str:
        return f"{DATASET_TITLES[self.dataset]}-{PROTOCOL_TITLES[self.protocol]}"


def evaluate(
    windows: MotionWindows,
    statistics: PositionStatistics,
    methods: dict[str, Method],
    tasks: list[Task],
    batch_size: int = 256,
    progress: bool = True,
) -> dict[str, dict[str, dict[str, float]]]:
    """Scores every method on every task: ``{method: {metric: {label: value}}}``."""
    scores = {name: {metric: {} for metric in METRICS} for name in methods}
    batches = range(0, len(windows), batch_size)
    with tqdm(total=len(methods) * len(tasks) * len(batches), desc="benchmark", disable=not progress) as bar:
        for task in tasks:
            if task.num_frames > windows.window:
                raise ValueError(f"task {task.label} needs {task.num_frames} frames; the windows have {windows.window}")
            scored = ~task.known_frames
            true_quaternions = windows.global_quaternions[:, : task.num_frames][:, scored]
            true_positions = windows.global_positions[:, : task.num_frames][:, scored]
            for name, method in methods.items():
                bar.set_postfix_str(f"{name}, {task.label}")
                predicted_roots, predicted_rotations = [], []
                for start in batches:
                    roots, rotations = fill_task_batch(method, name, windows, task, slice(start, start + batch_size))
                    predicted_roots.append(roots[:, scored])
                    predicted_rotations.append(rotations[:, scored])
                    bar.update()
                quaternions, positions = forward_kinematics_quaternion(
                    np.concatenate(predicted_rotations), np.concatenate(predicted_roots), windows.skeleton
                )
                scores[name]["l2q"][task.label] = metrics.l2q(quaternions, true_quaternions)
                scores[name]["l2p"][task.label] = metrics.l2p(
                    positions, true_positions, statistics.mean, statistics.std
                )
                scores[name]["npss"][task.label] = metrics.npss(quaternions, true_quaternions)
    return scores


def fill_task_batch(method: Method, name: str, windows: MotionWindows, task: Task, batch: slice):
    roots = windows.root_positions[batch, : task.num_frames]
    rotations = windows.local_quaternions[batch, : task.num_frames]
    known = np.broadcast_to(task.known_frames[None, :, None], rotations.shape[:-1]).copy()
    given_roots = np.where(known[..., :1], roots, 0.0)
    given_rotations = np.where(known[..., None], rotations, np.array([1.0, 0.0, 0.0, 0.0]))
    filled_roots, filled_rotations = method(given_roots, given_rotations, known, windows.skeleton)
    filled_roots, filled_rotations = np.asarray(filled_roots), np.asarray(filled_rotations)
    if filled_roots.shape != roots.shape or filled_rotations.shape != rotations.shape:
        raise ValueError(
            f"method {name!r} returned shapes {filled_roots.shape} and {filled_rotations.shape}; "
            f"expected {roots.shape} and {rotations.shape}"
        )
    return filled_roots, filled_rotations


def run_benchmark(
    data_dir: str | os.PathLike,
    protocol: str = "mib",
    methods: dict[str, Method] | None = None,
    dataset: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> BenchmarkResult:
    """The whole protocol on a data directory: train statistics, test windows,
    scores of the baselines followed by ``methods``."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; expected one of {', '.join(PROTOCOLS)}")
    dataset = dataset or dataset_of(data_dir)
    all_methods = baseline_methods()
    for name, method in (methods or {}).items():
        if name in all_methods:
            raise ValueError(f"method name {name!r} is taken")
        all_methods[name] = method
    statistics = l2p_statistics(data_dir, dataset, cache_dir, progress)
    windows = load_windows(data_dir, "test", EVALUATION_WINDOW, EVALUATION_OFFSET, dataset, cache_dir, progress)
    scores = evaluate(windows, statistics, all_methods, PROTOCOLS[protocol](), progress=progress)
    return BenchmarkResult(protocol, dataset, str(data_dir), len(windows), statistics.num_windows, scores)


_DECIMALS = {"l2q": 3, "l2p": 3, "npss": 5}
_COLUMN_NAMES = {"mib": "n", "keys": "k"}


def format_table(result: BenchmarkResult) -> str:
    """One block per metric: rows = methods, columns = transition lengths (or
    key spacings), then each method's ratio to interpolation."""
    lines = [
        f"{result.title} on {result.data_dir}",
        f"split test: {result.num_windows} windows of {EVALUATION_WINDOW} frames (offset {EVALUATION_OFFSET}); "
        f"L2P statistics from {result.num_statistics_windows} train windows",
        provenance_line(),
    ]
    names = list(result.scores)
    name_width = max(len(name) for name in names)
    for metric in METRICS:
        labels = list(result.scores[names[0]][metric])
        columns = [f"{_COLUMN_NAMES[result.protocol]}={label}" for label in labels]
        reference = result.scores.get(REFERENCE_METHOD, {}).get(metric, {})
        header = f"{metric.upper():<{name_width}} | {_row(columns, 9)} | {_row(columns, 6)}"
        lines += ["", f"{header} (/ {REFERENCE_METHOD})"]
        for name in names:
            values = [result.scores[name][metric][label] for label in labels]
            cells = [f"{value:.{_DECIMALS[metric]}f}" for value in values]
            ratios = [_ratio(value, reference.get(label)) for value, label in zip(values, labels, strict=True)]
            lines.append(f"{name:<{name_width}} | {_row(cells, 9)} | {_row(ratios, 6)}")
    return "\n".join(lines)


def format_l2p_over_reference(scores: dict, names, protocol: str) -> str:
    """A compact L2P table (``scores`` as :attr:`BenchmarkResult.scores`): a header of the task labels, then per
    method in ``names`` each label's L2P and its ratio to REFERENCE_METHOD's."""
    reference = scores[REFERENCE_METHOD]["l2p"]
    lines = [f"{'':24}" + "".join(f"{_COLUMN_NAMES[protocol]}={label:<14}" for label in reference)]
    for name in names:
        cells = [
            f"{value:.3f} ({value / reference[label]:.2f}x)".ljust(16) for label, value in scores[name]["l2p"].items()
        ]
        lines.append(f"{name:<24}" + "".join(cells))
    return "\n".join(lines)


def _ratio(value: float, reference: float | None) -> str:
    return f"{value / reference:.2f}" if reference else "-"


def _row(cells: list[str], width: int) -> str:
    return " ".join(f"{cell:>{width}}" for cell in cells)
