"""Motion prediction: the H36M-PRED protocol (docs/benchmark.md section 3), its
training data, and prediction on the Bandai-Namco-2 test windows (issue 6).

Human3.6M conventions, those of Mao et al. 2020 ("History repeats itself",
code: wei-mao-2019/HisRepItself) unless said otherwise:

- 50 Hz -> 25 Hz by keeping every 2nd frame.
- The global root translation and rotation are zeroed (their ``[:, 0:6] =
  0``), for training and test alike: every pose is expressed in its own
  pelvis frame, which is what MPJPE and the Euler error score. (The
  integrated root of this release would not give a world frame to turn about
  anyway: it lives in the first frame's pelvis axes, tilted some 20 degrees
  off vertical.) Such windows are already canonical for
  :mod:`.framing`: the root sits at the origin, its facing never changes.
- Skeleton: the 21 joints whose rotation varies (:data:`PREDICTION_JOINTS`).
  The other 11 (end sites, thumbs, wrist ends) have a zero exponential map
  in every frame of the release, so dropping them loses nothing: the metrics
  put them back with the identity rotation and use the 32-joint
  :func:`.h36m.h36m_skeleton`. The kept joints form a sub-tree (each one's
  parent is kept), so their offsets stay as they are.
- Splits: train S1, S6, S7, S8, S9; validation S11; test S5. Missing files
  are reported and skipped.
- Test windows: 10 observed + 25 predicted frames. Per action and
  sub-sequence, starts drawn as Mao et al.'s ``find_indices_256``: one
  ``RandomState(1234567890)``, draws ``randint(16, frames - 150)`` taking
  turns between the sub-sequences, window start = draw + 50 - 10 (so the 25
  predicted frames are those of their 50-frame-input setting). With both
  sub-sequences that is 128 + 128, exactly their windows; an action with
  one sub-sequence gets all 256 draws from it. On the shared copy of the
  data that is 256 windows for each of 13 actions; directions and
  sittingdown come from their sub-sequence 2 alone, discussion and waiting
  (no S5 file) are not covered.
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

import hashlib
import json
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..data import h36m
from ..data.windows import (
    EVALUATION_OFFSET,
    EVALUATION_WINDOW,
    MotionWindows,
    default_cache_dir,
    load_windows,
    window_starts,
)
from ..motion import baselines, framing, rotations
from ..motion.framing import CONTEXT_FRAMES
from ..motion.skeleton import Skeleton, forward_kinematics_quaternion
from .benchmark import Method, Task, fill_task_batch
from .provenance import provenance_line

logger = logging.getLogger(__name__)

FRAME_RATE_HZ = h36m.FRAME_RATE_HZ // 2
TRAIN_SUBJECTS = ("S1", "S6", "S7", "S8", "S9")
VALIDATION_SUBJECTS = ("S11",)
TEST_SUBJECT = "S5"
OBSERVED_FRAMES = CONTEXT_FRAMES
PREDICTED_FRAMES = 25
HORIZONS_MS = (80, 160, 320, 400, 560, 1000)
WINDOWS_PER_ACTION = 256
TEST_SEED = 1234567890  # Mao et al.'s (after Jain et al.'s SRNN code)
METRICS = ("mpjpe", "euler_mae")
METRIC_TITLES = {"mpjpe": "MPJPE (mm)", "euler_mae": "Euler angle error (rad)"}
REFERENCE_METHOD = "zero_velocity"

# joints of h36m.JOINT_NAMES whose exponential map is not zero somewhere in the release
PREDICTION_JOINTS = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 24, 25, 26, 27)
_STATIC_JOINTS = tuple(sorted(set(range(len(h36m.JOINT_NAMES))) - set(PREDICTION_JOINTS)))
_MAO_DRAW_MARGIN, _MAO_FIRST_DRAW, _MAO_INPUT_FRAMES = 150, 16, 50
_MARTINEZ_STD_THRESHOLD = 1e-4
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_CACHE_FORMAT = 2  # bump when what is cached (sequence_to_prediction_frames) changes
# 50 Hz -> 25 Hz keeps frames 0, 2, 4, ... (the test protocol); training also takes 1, 3, 5, ...: the
# same motion sampled half a frame later, twice the windows at no cost to the protocol
TEST_PHASE, TRAINING_PHASES = 0, (0, 1)

BN2_PREDICTED_FRAMES = (10, 20, 30)  # reported frames after the 10 known ones


def prediction_skeleton() -> Skeleton:
    """The 21 moving joints of the Human3.6M skeleton, offsets in millimetres."""
    full = h36m.h36m_skeleton()
    index = {joint: i for i, joint in enumerate(PREDICTION_JOINTS)}
    parents = np.array([-1 if full.parents[j] < 0 else index[full.parents[j]] for j in PREDICTION_JOINTS])
    return Skeleton(tuple(full.names[j] for j in PREDICTION_JOINTS), parents, full.offsets[list(PREDICTION_JOINTS)])


def to_h36m_skeleton(local_quaternions: np.ndarray) -> np.ndarray:
    """(..., 21, 4) on :func:`prediction_skeleton` -> (..., 32, 4) on the full skeleton, the identity elsewhere."""
    full = np.broadcast_to(_IDENTITY, local_quaternions.shape[:-2] + (len(h36m.JOINT_NAMES), 4)).copy()
    full[..., PREDICTION_JOINTS, :] = local_quaternions
    return full


def sequence_to_prediction_frames(sequence: np.ndarray, name: str = "", phase: int = TEST_PHASE) -> np.ndarray:
    """A (T, 99) 50 Hz exponential-map sequence -> local quaternions at 25 Hz (its frames ``phase``,
    ``phase`` + 2, ...) with the root zeroed, sign-continuous along time."""
    static_columns = 3 + 3 * np.array(_STATIC_JOINTS)[:, None] + np.arange(3)
    if np.any(sequence[:, static_columns.ravel()] != 0.0):
        raise ValueError(f"{name or 'sequence'}: rotates a joint that is static in the Human3.6M release")
    frames = sequence[phase::2].copy()
    frames[:, :6] = 0.0
    motion = h36m.h36m_sequence_to_motion(frames, frame_time=1.0 / FRAME_RATE_HZ, name=name)
    return motion.local_quaternions[:, PREDICTION_JOINTS]


def load_h36m_sequences(
    data_dir: str | os.PathLike,
    subjects: Iterable[int | str],
    actions: Iterable[str] | None = None,
    cache_dir: str | os.PathLike | None = None,
    phase: int = TEST_PHASE,
) -> tuple[dict[tuple[str, str, int], np.ndarray], list[Path]]:
    """25 Hz local quaternions (T, 21, 4) of each existing ``S<k>/<action>_<sub>.txt``, by ``("S5", action,
    sub)``, and the paths that are missing (logged, never an error). Each subject's converted files are
    cached in ``cache_dir`` (:func:`.windows.default_cache_dir` when None)."""
    actions = h36m.ACTIONS if actions is None else tuple(actions)
    unknown = sorted(set(actions) - set(h36m.ACTIONS))
    if unknown:
        raise ValueError(f"unknown Human3.6M actions {unknown}; the actions are {list(h36m.ACTIONS)}")
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise FileNotFoundError(f"{data_dir}: not a directory of Human3.6M subjects (S1, S5, ...)")
    sequences, missing = {}, []
    for subject in map(_subject_name, subjects):
        subject_sequences = _load_subject(data_dir, subject, Path(cache_dir or default_cache_dir()), phase)
        for action in actions:
            for subaction in h36m.SUBACTIONS:
                key = (subject, action, subaction)
                if key in subject_sequences:
                    sequences[key] = subject_sequences[key]
                else:
                    missing.append(_sequence_path(data_dir, key))
    if missing:
        logger.warning("%d Human3.6M files missing under %s: %s", len(missing), data_dir, _names(missing, data_dir))
    return sequences, missing


def _subject_name(subject: int | str) -> str:
    text = str(subject).upper()
    return text if text.startswith("S") else f"S{text}"


def _sequence_path(data_dir: Path, key: tuple[str, str, int]) -> Path:
    subject, action, subaction = key
    return data_dir / subject / f"{action}_{subaction}.txt"


def _names(paths: Iterable[Path], data_dir: Path) -> list[str]:
    return [str(path.relative_to(data_dir)) for path in paths]


def _load_subject(data_dir: Path, subject: str, cache_dir: Path, phase: int) -> dict[tuple[str, str, int], np.ndarray]:
    keys = [(subject, action, sub) for action in h36m.ACTIONS for sub in h36m.SUBACTIONS]
    present = [key for key in keys if _sequence_path(data_dir, key).is_file()]
    stats = [(f"{key[1]}_{key[2]}", *_mtime_and_size(_sequence_path(data_dir, key))) for key in present]
    # the reader's source is part of the key, so a fix to the conversion invalidates old caches
    reader = hashlib.sha1(Path(h36m.__file__).read_bytes()).hexdigest()
    payload = json.dumps([_CACHE_FORMAT, str((data_dir / subject).resolve()), reader, stats, phase])
    cache_path = cache_dir / f"h36m-prediction-{subject}-{hashlib.sha1(payload.encode()).hexdigest()[:16]}.npz"
    if cache_path.exists():
        try:
            with np.load(cache_path, allow_pickle=False) as data:
                parts = np.split(data["local_quaternions"], np.cumsum(data["lengths"])[:-1])
                return {key: part for key, part in zip(present, parts, strict=True)}
        except (OSError, KeyError, ValueError):
            pass  # unreadable (e.g. written by another version): convert again and replace it
    sequences = {}
    for key in present:
        path = _sequence_path(data_dir, key)
        sequences[key] = sequence_to_prediction_frames(h36m.read_h36m_sequence(path), str(path), phase)
    if sequences:
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        temporary = cache_path.with_name(f"{cache_path.stem}.{os.getpid()}.tmp.npz")
        np.savez(
            temporary,
            lengths=np.array([len(s) for s in sequences.values()], dtype=np.int64),
            local_quaternions=np.concatenate(list(sequences.values())),
        )
        os.replace(temporary, cache_path)  # atomic: parallel loaders never see a partial file
    return sequences


def _mtime_and_size(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_mtime_ns, stat.st_size


def _windows_of(sequences: dict, starts: dict, window: int) -> MotionWindows:
    """Cuts ``window`` frames at ``starts[key]`` from each sequence, on :func:`prediction_skeleton`."""
    keys = [key for key in sequences if len(starts[key])]
    if not keys:
        raise ValueError(f"no Human3.6M sequence is long enough for windows of {window} frames")
    local_quaternions = np.concatenate(
        [sequences[key][np.asarray(starts[key])[:, None] + np.arange(window)] for key in keys]
    )
    file_index = np.concatenate([np.full(len(starts[key]), i) for i, key in enumerate(keys)]).astype(np.int64)
    return MotionWindows(
        skeleton=prediction_skeleton(),
        root_positions=np.zeros(local_quaternions.shape[:2] + (3,)),
        local_quaternions=local_quaternions,
        files=tuple(f"{subject}/{action}_{sub}" for subject, action, sub in keys),
        file_index=file_index,
        start_frame=np.concatenate([starts[key] for key in keys]).astype(np.int64),
        frame_time=1.0 / FRAME_RATE_HZ,
    )


def load_h36m_windows(
    data_dir: str | os.PathLike,
    subjects: Iterable[int | str],
    window: int,
    offset: int,
    actions: Iterable[str] | None = None,
    cache_dir: str | os.PathLike | None = None,
    phases: Iterable[int] = (TEST_PHASE,),
) -> MotionWindows:
    """Training (or validation) windows at 25 Hz on :func:`prediction_skeleton`: in every existing file
    of ``subjects``, sampled at each of ``phases`` (0: the 50 Hz frames 0, 2, ...; 1: frames 1, 3, ...),
    windows start at 0, offset, 2*offset, ... while start + window < frames. Root at the origin with
    the identity rotation in every frame (already canonical; see the module notes). The train split
    has about 152,000 frames per phase; each window takes ``window`` * 0.7 KB."""
    phases, parts = tuple(phases), []
    for phase in phases:
        sequences, _ = load_h36m_sequences(data_dir, subjects, actions, cache_dir, phase)
        starts = {key: window_starts(len(frames), window, offset) for key, frames in sequences.items()}
        parts.append(_windows_of(sequences, starts, window))
    if len(parts) == 1:
        return parts[0]
    file_counts = np.cumsum([0] + [len(part.files) for part in parts[:-1]])
    return replace(
        parts[0],
        root_positions=np.concatenate([part.root_positions for part in parts]),
        local_quaternions=np.concatenate([part.local_quaternions for part in parts]),
        files=tuple(f"{name}@{phase}" for phase, part in zip(phases, parts, strict=True) for name in part.files),
        file_index=np.concatenate([part.file_index + first for part, first in zip(parts, file_counts, strict=True)]),
        start_frame=np.concatenate([part.start_frame for part in parts]),
    )


def mao_window_starts(frames_per_subsequence: dict[int, int], count: int = WINDOWS_PER_ACTION, seed: int = TEST_SEED):
    """Start frames of the ``OBSERVED + PREDICTED`` frame test windows of one action, by sub-sequence,
    as Mao et al.'s ``find_indices_256``: draws alternate between the sub-sequences (in the given
    order), ``count // len(...)`` each. A sub-sequence too short to draw from gives none."""
    usable = {sub: n for sub, n in frames_per_subsequence.items() if n - _MAO_DRAW_MARGIN > _MAO_FIRST_DRAW}
    rng = np.random.RandomState(seed)
    starts = {sub: [] for sub in frames_per_subsequence}
    for _ in range(count // max(len(usable), 1)):
        for sub, frames in usable.items():
            draw = rng.randint(_MAO_FIRST_DRAW, frames - _MAO_DRAW_MARGIN)
            starts[sub].append(draw + _MAO_INPUT_FRAMES - OBSERVED_FRAMES)
    return {sub: np.array(s, dtype=np.int64) for sub, s in starts.items()}


@dataclass
class H36MTestSet:
    """The H36M-PRED test windows: per covered action, ``OBSERVED + PREDICTED`` frames each."""

    data_dir: str
    subject: str
    seed: int
    windows: dict[str, MotionWindows]  # by action, in h36m.ACTIONS order
    missing: list[Path]

    @property
    def actions(self) -> list[str]:
        return list(self.windows)

    @property
    def uncovered_actions(self) -> list[str]:
        return [action for action in h36m.ACTIONS if action not in self.windows]


def load_h36m_test_set(
    data_dir: str | os.PathLike,
    subject: str = TEST_SUBJECT,
    count: int = WINDOWS_PER_ACTION,
    seed: int = TEST_SEED,
    cache_dir: str | os.PathLike | None = None,
) -> H36MTestSet:
    """Mao et al.'s seeded sample of ``count`` windows per action of ``subject``, over the sub-sequences
    that exist; an action with no file left is not covered."""
    subject = _subject_name(subject)
    sequences, missing = load_h36m_sequences(data_dir, [subject], cache_dir=cache_dir)
    window = OBSERVED_FRAMES + PREDICTED_FRAMES
    windows = {}
    for action in h36m.ACTIONS:
        present = {key: frames for key, frames in sequences.items() if key[1] == action}
        if not present:
            continue
        starts = mao_window_starts({key[2]: len(frames) for key, frames in present.items()}, count, seed)
        if sum(len(s) for s in starts.values()):
            windows[action] = _windows_of(present, {key: starts[key[2]] for key in present}, window)
    return H36MTestSet(str(data_dir), subject, seed, windows, missing)


def h36m_joint_positions(local_quaternions: np.ndarray) -> np.ndarray:
    """Local quaternions (..., 32, 4) -> joint positions (..., 32, 3) in mm, root at the origin with
    the identity rotation whatever the input's root (Mao et al.'s zeroed root)."""
    rotations_without_root = local_quaternions.copy()
    rotations_without_root[..., 0, :] = _IDENTITY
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


def _with_baselines(methods: dict[str, Method] | None) -> dict[str, Method]:
    all_methods = baseline_methods()
    for name, method in (methods or {}).items():
        if name in all_methods:
            raise ValueError(f"method name {name!r} is taken")
        all_methods[name] = method
    return all_methods


def _predict(method: Method, name: str, windows: MotionWindows, task: Task, batch_size: int):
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
                _, quaternions = _predict(method, name, windows, task, batch_size)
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
    return H36MResult(test_set, evaluate_h36m(test_set, _with_baselines(methods), progress=progress))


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
        f"missing files: {', '.join(_names(test_set.missing, data_dir)) or 'none'}",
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
        roots, quaternions = _predict(method, name, windows, task, batch_size)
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
    scores = evaluate_bn2_prediction(windows, _with_baselines(methods), progress=progress)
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
