"""Dataset windows as the LAFAN1 protocol prepares them (docs/benchmark.md section 1).

A directory of BVH clips is split into train and test by file name, cut
into fixed-length windows, and every window is put in the canonical frame
(root x/z centred over the window, facing +X at the last context frame).
The parsed clips are cached on disk, so a second load of 2,902 files takes
seconds; windows of any length and offset are cut from the cached clips. A
split's clips also go into one compact file, a clip pack (:func:`write_clip_pack`),
that stands in for the folder wherever a data directory is read: for training
on a machine the BVH files are not on.

Quaternion signs follow Harvey et al.: sign flips along time are removed
from each clip's local quaternions once at load time, and global
quaternions come from forward kinematics by quaternion products, which
keeps that continuity (a detour through matrices would not).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..motion import baselines, framing, rotations
from ..motion.framing import CONTEXT_FRAMES, REFERENCE_FRAME
from ..motion.skeleton import Skeleton, forward_kinematics_quaternion

STATISTICS_WINDOW, STATISTICS_OFFSET = 50, 20  # train split, for the L2P statistics
EVALUATION_WINDOW, EVALUATION_OFFSET = 65, 40  # test split, for the benchmarks

_FILE_PATTERNS = {
    "bandai": re.compile(r"^dataset-2_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<number>\d+)\.bvh$"),
    "bandai1": re.compile(r"^dataset-1_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<number>\d+)\.bvh$"),
    "lafan1": re.compile(r"^(?P<theme>[A-Za-z]+)(?P<take>\d+)_subject(?P<subject>\d+)\.bvh$"),
    # Human3.6M takes carried onto another skeleton (data/h36m_onto.py), found in clip packs only
    "h36m-onto": re.compile(r"^h36m_S(?P<subject>\d+)_(?P<content>[a-z]+)_(?P<number>\d+)$"),
}
DATASETS = tuple(_FILE_PATTERNS)
# Bandai-Namco-1's test split is whole contents that no training file holds (a gesture, a kick, a side step), so
# that its benchmark measures motions a model trained on the train split (and on Bandai-Namco-2) has not seen
BANDAI_1_TEST_CONTENTS = ("byebye", "kick", "walk-left")
SPLITS = ("train", "test")
_CACHE_FORMAT = 1  # bump when what is cached changes


def detect_dataset(file_names) -> str:
    """The dataset kind whose naming scheme every file name follows."""
    names = list(file_names)
    if not names:
        raise ValueError("no BVH files to detect the dataset from")
    for dataset, pattern in _FILE_PATTERNS.items():
        if all(pattern.match(name) for name in names):
            return dataset
    raise ValueError(
        f"cannot tell the dataset from file names such as {names[0]!r}: expected Bandai-Namco-2 "
        "('dataset-2_<content>_<style>_<NNN>.bvh') or LAFAN1 ('<theme><take>_subject<k>.bvh') names"
    )


def dataset_of(data_dir: str | os.PathLike) -> str:
    """The dataset kind of a directory (or a clip pack), from its BVH file names."""
    data_dir = Path(data_dir)
    if data_dir.is_file():
        with np.load(data_dir, allow_pickle=False) as pack:
            return detect_dataset(str(name) for name in pack["files"])
    return detect_dataset(_bvh_names(data_dir))


def _name_parts(file_name: str, dataset: str) -> re.Match:
    if dataset not in _FILE_PATTERNS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {', '.join(DATASETS)}")
    match = _FILE_PATTERNS[dataset].match(file_name)
    if match is None:
        raise ValueError(f"{file_name}: not a {dataset} file name")
    return match


def split_of(file_name: str, dataset: str) -> str:
    """'test' or 'train': Bandai-Namco-2 files numbered by a multiple of 5, Bandai-Namco-1 files of the
    contents :data:`BANDAI_1_TEST_CONTENTS`, LAFAN1's subject 5 and Human3.6M's subject 5 are the test split."""
    match = _name_parts(file_name, dataset)
    if dataset == "bandai":
        return "test" if int(match["number"]) % 5 == 0 else "train"
    if dataset == "bandai1":
        return "test" if match["content"] in BANDAI_1_TEST_CONTENTS else "train"
    return "test" if int(match["subject"]) == 5 else "train"


def content_of(file_name: str, dataset: str) -> str:
    """A Bandai-Namco file's content, the motion it holds ('walk', 'byebye', ...), a Human3.6M take's action;
    a LAFAN1 file's theme."""
    match = _name_parts(file_name, dataset)
    return match["theme"] if dataset == "lafan1" else match["content"]


def window_starts(num_frames: int, window: int, offset: int) -> np.ndarray:
    """Start frames 0, offset, 2*offset, ... while start + window < num_frames
    (strictly less, as in the LAFAN1 code: a clip of exactly ``window`` frames
    gives no window)."""
    if window < 1 or offset < 1:
        raise ValueError(f"window ({window}) and offset ({offset}) must be positive")
    return np.arange(0, max(num_frames - window, 0), offset)


def prepare_windows(root_positions: np.ndarray, local_quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Puts windows (N, W, 3) / (N, W, J, 4) in the canonical frame: the root's
    mean x and z over the window to the origin, then a turn about Y that takes
    the root's facing at frame 9 onto +X. Only the root changes; the other
    local rotations are relative to their parents and stay."""
    offset, turn = framing.canonical_transform(root_positions, local_quaternions[..., 0, :], REFERENCE_FRAME)
    positions, root_quaternions = framing.apply_transform(root_positions, local_quaternions[..., 0, :], offset, turn)
    quaternions = local_quaternions.copy()
    quaternions[..., 0, :] = root_quaternions
    return positions, quaternions


@dataclass
class MotionWindows:
    """Prepared windows of one split, all on one skeleton. The arrays are meant
    to be read, not changed: the global ones are computed once, on first use."""

    skeleton: Skeleton
    root_positions: np.ndarray  # (N, W, 3)
    local_quaternions: np.ndarray  # (N, W, J, 4), sign-continuous along time
    files: tuple[str, ...]  # source file names
    file_index: np.ndarray  # (N,) window -> index into files
    start_frame: np.ndarray  # (N,) first frame of the window in its file
    frame_time: float

    def __len__(self) -> int:
        return self.local_quaternions.shape[0]

    @property
    def window(self) -> int:
        return self.local_quaternions.shape[1]

    def source(self, index: int) -> tuple[str, int]:
        """(file name, start frame) of window ``index``."""
        return self.files[self.file_index[index]], int(self.start_frame[index])

    @cached_property
    def _global(self) -> tuple[np.ndarray, np.ndarray]:
        return forward_kinematics_quaternion(self.local_quaternions, self.root_positions, self.skeleton)

    @property
    def global_quaternions(self) -> np.ndarray:
        """(N, W, J, 4), from forward kinematics by quaternion products."""
        return self._global[0]

    @property
    def global_positions(self) -> np.ndarray:
        """(N, W, J, 3)."""
        return self._global[1]


@dataclass(frozen=True)
class PositionStatistics:
    """Mean and standard deviation of global joint positions per joint and axis,
    (J, 3) each: the L2P normalisation."""

    mean: np.ndarray
    std: np.ndarray
    num_windows: int

    @classmethod
    def of(cls, windows: MotionWindows) -> PositionStatistics:
        positions = windows.global_positions.reshape((-1,) + windows.global_positions.shape[-2:])
        return cls(mean=positions.mean(axis=0), std=positions.std(axis=0), num_windows=len(windows))


def load_windows(
    data_dir: str | os.PathLike,
    split: str,
    window: int,
    offset: int,
    dataset: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    speed: float = 1.0,
) -> MotionWindows:
    """Prepared windows of ``split`` ('train' or 'test') of the BVH files in
    ``data_dir``; ``dataset`` ('bandai' or 'lafan1') is detected from the file
    names when not given; ``speed``: the clips played that many times faster
    first (:func:`played_faster`)."""
    if window < CONTEXT_FRAMES:
        raise ValueError(f"a window needs at least {CONTEXT_FRAMES} frames (facing is taken at frame 9), not {window}")
    clips = load_clips(data_dir, split, dataset, cache_dir, progress)
    if speed != 1.0:
        clips = played_faster(clips, speed)
    starts_per_clip = [window_starts(length, window, offset) for length in clips.lengths]
    file_index = np.concatenate([np.full(len(s), i) for i, s in enumerate(starts_per_clip)]).astype(np.int64)
    start_frame = np.concatenate(starts_per_clip).astype(np.int64)
    if len(start_frame) == 0:
        raise ValueError(f"{data_dir}: no {split} clip is longer than {window} frames")
    frames = (clips.first_frames[file_index] + start_frame)[:, None] + np.arange(window)
    root_positions, local_quaternions = prepare_windows(clips.root_positions[frames], clips.local_quaternions[frames])
    return MotionWindows(
        skeleton=clips.skeleton,
        root_positions=root_positions,
        local_quaternions=local_quaternions,
        files=clips.files,
        file_index=file_index,
        start_frame=start_frame,
        frame_time=clips.frame_time,
    )


def played_faster(clips: Clips, speed: float) -> Clips:
    """Every clip played ``speed`` times as fast at the same frame rate: frame t shows the clip's time
    t * speed, between its frames by linear interpolation of the root and normalised interpolation of the
    (sign-continuous) quaternions. An animator's take is often faster than Bandai-Namco's walks and
    waves: on Bandai-Namco-2's test windows played twice as fast, the model trained at their own pace
    kept 6 % of its 63 % gain on its first guess with keys every 10 frames."""
    if speed <= 0.0:
        raise ValueError(f"speed must be positive, not {speed}")
    sources, lengths = [], []
    for first, length in zip(clips.first_frames, clips.lengths, strict=True):
        times = np.arange(0.0, length - 1 + 1e-9, speed)
        sources.append(first + times)
        lengths.append(len(times))
    roots, quaternions = baselines.resample(clips.root_positions, clips.local_quaternions, np.concatenate(sources))
    return dataclasses.replace(
        clips, lengths=np.array(lengths, dtype=np.int64), root_positions=roots, local_quaternions=quaternions
    )


def l2p_statistics(
    data_dir: str | os.PathLike,
    dataset: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> PositionStatistics:
    """The L2P normalisation: over all train windows of 50 frames, offset 20."""
    windows = load_windows(data_dir, "train", STATISTICS_WINDOW, STATISTICS_OFFSET, dataset, cache_dir, progress)
    return PositionStatistics.of(windows)


def default_cache_dir() -> Path:
    return Path(os.environ.get("MOTIONMAE_CACHE") or Path.home() / ".cache" / "motionmae")


@dataclass(frozen=True)
class Clips:
    """Every clip of a split, concatenated along time."""

    skeleton: Skeleton
    files: tuple[str, ...]
    lengths: np.ndarray  # (C,) frames per clip
    root_positions: np.ndarray  # (F, 3)
    local_quaternions: np.ndarray  # (F, J, 4)
    frame_time: float

    @property
    def first_frames(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)


def write_clip_pack(
    data_dir: str | os.PathLike,
    path: str | os.PathLike,
    split: str = "train",
    dataset: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> Path:
    """One split of a BVH folder as a single compressed file that reads in place of the folder.
    Rotations are kept as float16 (within about 0.04 degrees) and root positions as float32:
    Bandai-Namco-2's train split takes 47 MB against 417 MB of BVH files."""
    return write_clips(load_clips(data_dir, split, dataset, cache_dir, progress), path)


def write_clips(clips: Clips, path: str | os.PathLike) -> Path:
    """Clips as a clip pack (a BVH folder's split, or clips made elsewhere: :mod:`.h36m_onto`)."""
    path = Path(path)
    _write_cache(path, clips, compact=True)
    return path


def load_clips(data_dir, split, dataset=None, cache_dir=None, progress=True) -> Clips:
    """One split of a BVH folder (parsed once, then cached) or a clip pack, as clips."""
    data_dir = Path(data_dir)
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected 'train' or 'test'")
    if data_dir.is_file():
        return _read_clip_pack(data_dir, split, dataset)
    names = _bvh_names(data_dir)
    dataset = dataset or detect_dataset(names)
    names = [name for name in names if split_of(name, dataset) == split]
    if not names:
        raise ValueError(f"{data_dir}: no {dataset} files in the {split} split")

    cache_path = Path(cache_dir or default_cache_dir()) / f"clips-{dataset}-{split}-{_cache_key(data_dir, names)}.npz"
    if cache_path.exists():
        try:
            return _read_cache(cache_path)
        except (OSError, KeyError, ValueError):
            pass  # unreadable (e.g. a partial write from another tool): parse again and replace it
    clips = _parse_clips(data_dir, names, progress)
    _write_cache(cache_path, clips)
    return clips


def _bvh_names(data_dir: Path) -> list[str]:
    if not data_dir.is_dir():
        raise FileNotFoundError(f"{data_dir}: not a directory of BVH files")
    names = sorted(path.name for path in data_dir.glob("*.bvh"))
    if not names:
        raise FileNotFoundError(f"{data_dir}: no .bvh files")
    return names


def _cache_key(data_dir: Path, names: list[str]) -> str:
    from ..motion import bvh

    stats = [(name, *_mtime_and_size(data_dir / name)) for name in names]
    # the reader's source is part of the key, so a fix to the reader invalidates old caches
    reader = hashlib.sha1(Path(bvh.__file__).read_bytes()).hexdigest()
    payload = json.dumps([_CACHE_FORMAT, str(data_dir.resolve()), reader, stats])
    return hashlib.sha1(payload.encode()).hexdigest()[:16]


def _mtime_and_size(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_mtime_ns, stat.st_size


def _parse_clips(data_dir: Path, names: list[str], progress: bool) -> Clips:
    from ..motion.bvh import read_bvh

    skeleton, frame_time = None, None
    root_positions, local_quaternions = [], []
    for name in tqdm(names, desc=f"reading {data_dir.name}", unit="file", disable=not progress):
        motion = read_bvh(data_dir / name)
        if skeleton is None:
            skeleton, frame_time, first = motion.skeleton, motion.frame_time, name
        else:
            check_same_skeleton(skeleton, motion.skeleton, name, first)
            if not np.isclose(motion.frame_time, frame_time, rtol=1e-4):
                raise ValueError(f"{name}: frame time {motion.frame_time} differs from {first}'s {frame_time}")
        root_positions.append(motion.root_positions)
        local_quaternions.append(rotations.remove_quaternion_sign_flips(motion.local_quaternions))
    return Clips(
        skeleton=skeleton,
        files=tuple(names),
        lengths=np.array([len(p) for p in root_positions], dtype=np.int64),
        root_positions=np.concatenate(root_positions),
        local_quaternions=np.concatenate(local_quaternions),
        frame_time=frame_time,
    )


# Bone offsets may differ by this share of the longest bone: Bandai-Namco-1's headers differ by 0.4 mm on a
# 45 cm bone, far below what a capture resolves; the windows take the first file's offsets.
OFFSET_TOLERANCE = 2e-3


def check_same_skeleton(expected: Skeleton, found: Skeleton, name: str, first: str) -> None:
    # the root's offset and the End Sites are unused (the root position is part of the motion), so they may differ
    tolerance = OFFSET_TOLERANCE * float(np.abs(expected.offsets[1:]).max(initial=1.0))
    if (
        expected.names != found.names
        or not np.array_equal(expected.parents, found.parents)
        or not np.allclose(expected.offsets[1:], found.offsets[1:], rtol=0.0, atol=tolerance)
    ):
        raise ValueError(f"{name}: skeleton differs from {first}'s; windows need one skeleton")


def _read_clip_pack(path: Path, split: str, dataset: str | None) -> Clips:
    try:
        clips = _read_cache(path)
    except (OSError, KeyError, ValueError) as error:
        raise ValueError(f"{path}: not a clip pack (write one with `motionmae pack`): {error}") from error
    dataset = dataset or detect_dataset(clips.files)
    splits = sorted({split_of(name, dataset) for name in clips.files})
    if splits != [split]:
        raise ValueError(f"{path}: a pack of the {' and '.join(splits)} split, not of the {split} split")
    # float16 leaves the quaternions a little off unit length
    unit = clips.local_quaternions / np.linalg.norm(clips.local_quaternions, axis=-1, keepdims=True)
    return dataclasses.replace(clips, local_quaternions=unit)


def _write_cache(path: Path, clips: Clips, compact: bool = False) -> None:
    """The clips as .npz; ``compact``: compressed, with float16 rotations and float32 roots."""
    path.parent.mkdir(parents=True, exist_ok=True)
    end_site_joints = np.array(sorted(clips.skeleton.end_sites), dtype=np.int64)
    temporary = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    save = np.savez_compressed if compact else np.savez
    save(
        temporary,
        names=np.array(clips.skeleton.names),
        parents=clips.skeleton.parents,
        offsets=clips.skeleton.offsets,
        end_site_joints=end_site_joints,
        end_site_offsets=np.array([clips.skeleton.end_sites[j] for j in end_site_joints]).reshape(-1, 3),
        files=np.array(clips.files),
        lengths=clips.lengths,
        root_positions=clips.root_positions.astype(np.float32 if compact else np.float64, copy=False),
        local_quaternions=clips.local_quaternions.astype(np.float16 if compact else np.float64, copy=False),
        frame_time=np.float64(clips.frame_time),
    )
    os.replace(temporary, path)  # atomic: parallel loaders never see a partial file


def _read_cache(path: Path) -> Clips:
    with np.load(path, allow_pickle=False) as data:
        end_sites = zip(data["end_site_joints"], data["end_site_offsets"], strict=True)
        skeleton = Skeleton(
            names=tuple(str(name) for name in data["names"]),
            parents=data["parents"],
            offsets=data["offsets"],
            end_sites={int(joint): offset for joint, offset in end_sites},
        )
        return Clips(
            skeleton=skeleton,
            files=tuple(str(name) for name in data["files"]),
            lengths=data["lengths"],
            root_positions=data["root_positions"].astype(np.float64, copy=False),
            local_quaternions=data["local_quaternions"].astype(np.float64, copy=False),
            frame_time=float(data["frame_time"]),
        )
