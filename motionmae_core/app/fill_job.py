"""The main job: a BVH take and which of its frames are keys in, the filled take out.

It writes the filled BVH, a PNG that sets the fill against interpolation (and
against the take itself, which is the ground truth when the input is mocap),
and a .blend when Blender's ``bpy`` module is installed.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..motion import engine, stopping
from ..motion.bvh import parse_bvh, read_bvh, write_bvh
from ..motion.skeleton import Motion
from .blender import blender_function
from .plots import plot_fill

KEY_SPEC_HELP = (
    "which frames are keys: 'every:N' (every N-th frame and the last), 'gap:A-B' (every frame but A..B), "
    "'predict:N' (the first N frames; the rest is predicted) or a list of frames '0,12,30'"
)


def known_frames_from_spec(spec: str, num_frames: int) -> np.ndarray:
    """(T,) bool from a key spec (see KEY_SPEC_HELP); frame numbers count from 0."""
    spec = re.sub(r"\s+", "", spec).lower()  # "0, 10, 272" as typed in a shell
    known = np.zeros(num_frames, dtype=bool)
    if match := re.fullmatch(r"every:(\d+)", spec):
        step = int(match[1])
        if step < 1:
            raise ValueError("every:N needs N >= 1")
        known[::step] = known[-1] = True
    elif match := re.fullmatch(r"gap:(\d+)-(\d+)", spec):
        first, last = int(match[1]), int(match[2])
        if not 0 < first <= last < num_frames - 1:
            raise ValueError(f"gap:{first}-{last} must lie inside frames 1..{num_frames - 2}")
        known[:] = True
        known[first : last + 1] = False
    elif match := re.fullmatch(r"predict:(\d+)", spec):
        count = int(match[1])
        if not 0 < count < num_frames:
            raise ValueError(f"predict:{count} must keep between 1 and {num_frames - 1} frames")
        known[:count] = True
    elif re.fullmatch(r"\d+(,\d+)*", spec):
        frames = np.array([int(f) for f in spec.split(",")])
        if frames.max() >= num_frames:
            raise ValueError(f"key frame {frames.max()} is past the take's last frame {num_frames - 1}")
        known[frames] = True
    else:
        raise ValueError(f"cannot read the key spec {spec!r}: {KEY_SPEC_HELP}")
    return known


@dataclass
class FillJobResult:
    bvh: Path
    png: Path
    blend: Path | None
    filled_frames: int
    method: str


def output_paths(motion: Motion, output_dir: Path) -> tuple[Path, Path, Path]:
    """Where the job writes the filled BVH, the PNG and the .blend."""
    stem = (motion.name or "take") + "_filled"
    return tuple(output_dir / f"{stem}{suffix}" for suffix in (".bvh", ".png", ".blend"))


def output_folder_problem(folder: Path) -> str | None:
    """Why files could not be written into ``folder`` (missing folders are made), or None where they can."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"{existing} is a file, not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable"
    return None


def check_output_dir(output_dir: Path) -> None:
    """Refuses, before any work, a folder the job could not write its files into."""
    problem = output_folder_problem(output_dir)
    if problem is not None:
        raise PermissionError(f"cannot write into {output_dir}: {problem}")


def run_fill_job(
    motion: Motion, known_frames: np.ndarray, model, output_dir: Path, label: str = "MotionMAE", truth: bool = True
) -> FillJobResult:
    """Fills ``motion`` where ``known_frames`` is False, with ``model`` (a loaded model or a baseline name).

    Every file is made and checked in a hidden folder inside ``output_dir`` first and only then
    renamed into place: a failure, or a SIGTERM, at any point leaves the files of an earlier run
    as they were and no half-written file or temporary folder behind.
    """
    known = np.repeat(known_frames[:, None], motion.skeleton.num_joints, axis=1)
    # a long take runs the model over thousands of windows: count them as they are filled
    windows = engine.windows_to_fill(motion, known, model)
    with tqdm(total=windows, desc=f"filling {motion.name or 'the take'}", unit="window", disable=not windows) as bar:
        filled = engine.fill_motion(motion, known, model, progress=bar.update)
    interpolated = engine.fill_motion(motion, known, "interpolation")
    _check_finite(filled, label)
    targets = output_paths(motion, output_dir)
    for target in targets:
        if target.is_dir():
            raise IsADirectoryError(f"cannot write {target}: a folder of that name is in the way")
    fills = {label: filled, "interpolation": interpolated}
    if truth:
        fills["ground truth"] = motion
    with staging_folder(output_dir) as staging:
        bvh_path, png_path, blend_path = (staging / target.name for target in targets)
        write_bvh(bvh_path, filled)
        _check_written_bvh(bvh_path, filled.num_frames)
        plot_fill(
            png_path, fills, known, joint=_busiest_hand(motion, known_frames), title=f"{motion.name}: {label} fill"
        )
        _check_written_png(png_path)
        written = [bvh_path, png_path]
        if _write_blend(bvh_path, blend_path):
            written.append(blend_path)
        for path in written:  # everything is made and checked: only renames are left
            os.replace(path, output_dir / path.name)
    blend = targets[2] if len(written) == 3 else None
    return FillJobResult(targets[0], targets[1], blend, int((~known_frames).sum()), label)


def _check_finite(motion: Motion, label: str) -> None:
    bad = ~np.isfinite(motion.root_positions).all(-1) | ~np.isfinite(motion.local_quaternions).all((-2, -1))
    if bad.any():
        frame = int(np.flatnonzero(bad)[0])
        raise engine.FillError(f"{label} gave a pose that is not finite (nan or inf) at frame {frame}; nothing written")


@contextlib.contextmanager
def staging_folder(output_dir: Path, prefix: str = ".motionmae-fill-"):
    """A hidden folder inside ``output_dir`` (made if need be) that is removed, whatever happens, on leaving;
    folders made for it are removed too if the job fails. SIGTERM and SIGHUP raise :class:`.stopping.Stopped` inside."""
    created = _make_folders(output_dir)
    succeeded = False
    try:
        with stopping.signals_raise("nothing was written"):
            staging = Path(tempfile.mkdtemp(prefix=prefix, dir=output_dir))
            try:
                yield staging
                succeeded = True
            finally:
                shutil.rmtree(staging, ignore_errors=True)
    finally:
        if not succeeded:
            for folder in reversed(created):
                with contextlib.suppress(OSError):  # only while empty: never anything of the user's
                    folder.rmdir()


def _make_folders(folder: Path) -> list[Path]:
    """Makes ``folder`` and its missing parents; returns those it made, outermost first."""
    missing = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    missing.reverse()
    for path in missing:
        path.mkdir(exist_ok=True)
    return missing


def _check_written_bvh(path: Path, num_frames: int) -> None:
    """Reads the file back: a short write (a full disk) or a damaged one is caught before it replaces anything."""
    try:
        written = parse_bvh(path)
    except ValueError as error:
        raise OSError(f"writing the filled BVH failed (a full disk?): {error}") from None
    if written.num_frames != num_frames:
        raise OSError(f"writing the filled BVH failed: {written.num_frames} of {num_frames} frames on disk")


def _check_written_png(path: Path) -> None:
    data = path.read_bytes() if path.is_file() else b""
    if not data.startswith(b"\x89PNG\r\n\x1a\n") or b"IEND" not in data[-12:]:
        raise OSError(f"writing the PNG failed (a full disk?): {path.name} is incomplete")


def _busiest_hand(motion: Motion, known_frames: np.ndarray) -> str:
    """The hand whose height changes most across the keys: the one worth looking at."""
    hands = [j for j, name in enumerate(motion.skeleton.names) if "hand" in name.lower()]
    if not hands:
        return motion.skeleton.names[-1]
    heights = motion.global_positions()[known_frames][:, hands, 1]
    return motion.skeleton.names[hands[int(np.argmax(np.ptp(heights, axis=0)))]]


def _write_blend(bvh_path: Path, blend_path: Path) -> bool:
    """The filled take as an armature in a .blend, in Blender (:mod:`.blender`); False without bpy."""
    try:
        write_blend = blender_function("write_blend")
    except ImportError:
        return False
    write_blend(bvh_path, blend_path)
    return True


def load_take(path: Path) -> Motion:
    motion = read_bvh(path)
    motion.name = motion.name or path.stem
    return motion
