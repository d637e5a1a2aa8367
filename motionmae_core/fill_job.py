"""The main job: a BVH take and which of its frames are keys in, the filled take out.

It writes the filled BVH, a PNG that sets the fill against interpolation (and
against the take itself, which is the ground truth when the input is mocap),
and a .blend when Blender's ``bpy`` module is installed.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import engine
from .bvh import read_bvh, write_bvh
from .plots import plot_fill
from .skeleton import Motion

KEY_SPEC_HELP = (
    "which frames are keys: 'every:N' (every N-th frame and the last), 'gap:A-B' (every frame but A..B), "
    "'predict:N' (the first N frames; the rest is predicted) or a list of frames '0,12,30'"
)


def known_frames_from_spec(spec: str, num_frames: int) -> np.ndarray:
    """(T,) bool from a key spec (see KEY_SPEC_HELP); frame numbers count from 0."""
    spec = spec.strip().lower()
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


def run_fill_job(
    motion: Motion, known_frames: np.ndarray, model, output_dir: Path, label: str = "MotionMAE", truth: bool = True
) -> FillJobResult:
    """Fills ``motion`` where ``known_frames`` is False, with ``model`` (a loaded model or a baseline name)."""
    known = np.repeat(known_frames[:, None], motion.skeleton.num_joints, axis=1)
    filled = engine.fill_motion(motion, known, model)
    interpolated = engine.fill_motion(motion, known, "interpolation")
    output_dir.mkdir(parents=True, exist_ok=True)
    stem = (motion.name or "take") + "_filled"
    bvh_path = output_dir / f"{stem}.bvh"
    _write_through_temporary(bvh_path, lambda path: write_bvh(path, filled))
    fills = {label: filled, "interpolation": interpolated}
    if truth:
        fills["ground truth"] = motion
    png_path = plot_fill(
        output_dir / f"{stem}.png",
        fills,
        known,
        joint=_busiest_hand(motion, known_frames),
        title=f"{motion.name}: {label} fill",
    )
    return FillJobResult(bvh_path, png_path, _write_blend(bvh_path), int((~known_frames).sum()), label)


def _busiest_hand(motion: Motion, known_frames: np.ndarray) -> str:
    """The hand whose height changes most across the keys: the one worth looking at."""
    hands = [j for j, name in enumerate(motion.skeleton.names) if "hand" in name.lower()]
    if not hands:
        return motion.skeleton.names[-1]
    heights = motion.global_positions()[known_frames][:, hands, 1]
    return motion.skeleton.names[hands[int(np.argmax(np.ptp(heights, axis=0)))]]


def _write_through_temporary(path: Path, write) -> None:
    """An interrupted write leaves the old file (or none), never half a file."""
    temporary = path.with_name(f".{path.name}.partial")
    try:
        write(temporary)
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)


def _write_blend(bvh_path: Path) -> Path | None:
    """The filled take as an armature in a .blend, through Blender's own BVH importer."""
    # a throwaway Blender configuration: the job must not touch the user's
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="motionmae-blender-"))
    try:
        import bpy
    except ImportError:
        return None
    import addon_utils  # Blender's own, importable once bpy is

    blend_path = bvh_path.with_suffix(".blend")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh")
    bpy.ops.import_anim.bvh(filepath=str(bvh_path), update_scene_fps=True, update_scene_duration=True)
    _write_through_temporary(
        blend_path, lambda path: bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, check_existing=False)
    )
    return blend_path


def load_take(path: Path) -> Motion:
    motion = read_bvh(path)
    motion.name = motion.name or path.stem
    return motion
