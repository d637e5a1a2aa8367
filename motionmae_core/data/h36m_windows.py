"""Human3.6M as the H36M-PRED protocol (docs/benchmark.md section 3) and its training read it: windows of
the 21 joints whose rotation varies, in their own pelvis frame, at 25 Hz, and the seeded test windows.

Conventions, those of Mao et al. 2020 ("History repeats itself", code: wei-mao-2019/HisRepItself) unless
said otherwise:

- 50 Hz -> 25 Hz by keeping every 2nd frame.
- The global root translation and rotation are zeroed (their ``[:, 0:6] =
  0``), for training and test alike: every pose is expressed in its own
  pelvis frame, which is what MPJPE and the Euler error score. (The
  integrated root of this release would not give a world frame to turn about
  anyway: it lives in the first frame's pelvis axes, tilted some 20 degrees
  off vertical.) Such windows are already canonical for
  :mod:`motionmae_core.motion.framing`: the root sits at the origin, its facing never changes.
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

from ..motion.framing import CONTEXT_FRAMES
from ..motion.skeleton import Skeleton
from . import h36m
from .windows import (
    MotionWindows,
    default_cache_dir,
    window_starts,
)

logger = logging.getLogger(__name__)

FRAME_RATE_HZ = h36m.FRAME_RATE_HZ // 2
TRAIN_SUBJECTS = ("S1", "S6", "S7", "S8", "S9")
VALIDATION_SUBJECTS = ("S11",)
TEST_SUBJECT = "S5"
OBSERVED_FRAMES = CONTEXT_FRAMES
PREDICTED_FRAMES = 25
WINDOWS_PER_ACTION = 256
TEST_SEED = 1234567890  # Mao et al.'s (after Jain et al.'s SRNN code)

# joints of h36m.JOINT_NAMES whose exponential map is not zero somewhere in the release
PREDICTION_JOINTS = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 24, 25, 26, 27)
_STATIC_JOINTS = tuple(sorted(set(range(len(h36m.JOINT_NAMES))) - set(PREDICTION_JOINTS)))
_MAO_DRAW_MARGIN, _MAO_FIRST_DRAW, _MAO_INPUT_FRAMES = 150, 16, 50
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_CACHE_FORMAT = 2  # bump when what is cached (sequence_to_prediction_frames) changes
# 50 Hz -> 25 Hz keeps frames 0, 2, 4, ... (the test protocol); training also takes 1, 3, 5, ...: the
# same motion sampled half a frame later, twice the windows at no cost to the protocol
TEST_PHASE, TRAINING_PHASES = 0, (0, 1)


def prediction_skeleton() -> Skeleton:
    """The 21 moving joints of the Human3.6M skeleton, offsets in millimetres."""
    full = h36m.h36m_skeleton()
    index = {joint: i for i, joint in enumerate(PREDICTION_JOINTS)}
    parents = np.array([-1 if full.parents[j] < 0 else index[full.parents[j]] for j in PREDICTION_JOINTS])
    return Skeleton(tuple(full.names[j] for j in PREDICTION_JOINTS), parents, full.offsets[list(PREDICTION_JOINTS)])


def to_h36m_skeleton(local_quaternions: np.ndarray) -> np.ndarray:
    """(..., 21, 4) on :func:`prediction_skeleton` -> (..., 32, 4) on the full skeleton, the identity elsewhere."""
    full = np.broadcast_to(IDENTITY, local_quaternions.shape[:-2] + (len(h36m.JOINT_NAMES), 4)).copy()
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
        logger.warning(
            "%d Human3.6M files missing under %s: %s", len(missing), data_dir, relative_names(missing, data_dir)
        )
    return sequences, missing


def _subject_name(subject: int | str) -> str:
    text = str(subject).upper()
    return text if text.startswith("S") else f"S{text}"


def _sequence_path(data_dir: Path, key: tuple[str, str, int]) -> Path:
    subject, action, subaction = key
    return data_dir / subject / f"{action}_{subaction}.txt"


def relative_names(paths: Iterable[Path], data_dir: Path) -> list[str]:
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
