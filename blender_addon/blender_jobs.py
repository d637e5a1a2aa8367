"""Blender work the command line asks for, through the ``motionmae.blender`` entry points (pyproject.toml,
:mod:`motionmae_core.app.blender`): a .blend of a filled take, Blender's Bezier keys as a baseline, and the
add-on's fill timed end to end. Not shipped in the extension."""

from __future__ import annotations

import tempfile
from pathlib import Path

import addon_utils  # Blender's own, importable once bpy is
import bpy
import numpy as np

from motionmae_core import runtime
from motionmae_core.model import export
from motionmae_core.motion import rotations
from motionmae_core.motion.bvh import write_bvh
from motionmae_core.motion.skeleton import Motion

from . import fill, keys, register, unregister
from .bezier_baseline import blender_bezier_between_keys as bezier_between_keys

__all__ = ["bezier_between_keys", "save_blend", "time_fill", "write_blend"]


def write_blend(bvh_path: Path, blend_path: Path) -> None:
    """The take of ``bvh_path`` as an armature in a .blend, through Blender's own BVH importer; an OSError
    says what failed."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh")
    try:
        bpy.ops.import_anim.bvh(filepath=str(bvh_path), update_scene_fps=True, update_scene_duration=True)
    except RuntimeError as error:  # Blender reports an operator's failure so
        raise OSError(f"Blender's BVH importer failed on the filled take: {error}") from None
    try:
        save_blend(blend_path)
    except RuntimeError as error:  # e.g. no space left on the disk
        raise OSError(f"saving {blend_path.name} failed: {error}") from None
    _check_written_blend(blend_path)


def save_blend(path: Path) -> None:
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, check_existing=False)


# an uncompressed .blend starts with BLENDER, a compressed one (the default since Blender 5.0) with zstd's magic
BLEND_MAGICS = (b"BLENDER", b"\x28\xb5\x2f\xfd")


def _check_written_blend(path: Path) -> None:
    """Blender's save can leave a short file (a full disk) without an error: read it back to be sure."""
    if _first_bytes(path, 7) not in BLEND_MAGICS and _first_bytes(path, 4) not in BLEND_MAGICS:
        raise OSError(f"saving {path.name} failed (a full disk?): the file is empty or not a .blend")
    try:
        with bpy.data.libraries.load(str(path)):  # reads the whole file; links nothing
            pass
    except OSError as error:
        raise OSError(f"saving {path.name} failed (a full disk?): Blender cannot read it back ({error})") from None


def _first_bytes(path: Path, count: int) -> bytes:
    try:
        with open(path, "rb") as file:
            return file.read(count)
    except FileNotFoundError:
        return b""


def time_fill(model, frames: int = 1000, key_every: int = 10, interpolate: bool = False) -> fill.FillReport:
    """The add-on's report (with its seconds, end to end: read keys, infer with the runtime, write keys where
    the fill does not keep the curves) of filling every gap of a ``frames``-frame action keyed every
    ``key_every`` frames and on its last, with the runtime of the torch ``model`` (its mean pose swinging, the
    root walking), or with Spline Interpolation (every gap's frames keyed) on the same take."""
    rng = np.random.default_rng(0)
    skeleton = model.skeleton
    mean_pose = rotations.rotation_6d_to_quaternion(model.rotation_mean.cpu().numpy().astype(np.float64))
    swing = 0.3 * np.sin(np.arange(frames)[:, None, None] * rng.uniform(0.03, 0.1, (1, skeleton.num_joints, 3)))
    local_quaternions = rotations.quaternion_multiply(mean_pose, rotations.axis_angle_to_quaternion(swing))
    root_positions = model.position_mean[0].cpu().numpy() + np.arange(frames)[:, None] * [1.0, 0.0, 0.0]
    motion = Motion(skeleton, root_positions, local_quaternions, 1 / 30, "speed")
    runtime_model = runtime.model_from_arrays(export.runtime_arrays(model))

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh")
    register()
    try:
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "speed.bvh"
            write_bvh(path, motion)
            bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode="QUATERNION", update_scene_fps=True)
        armature = bpy.context.object
        keyed_frames = np.unique(np.append(np.arange(1, frames + 1, key_every), frames))
        keys.keep_keys(keys.action_fcurves(armature), keyed_frames, keys.KeyStyle())
        return fill.fill_gaps(armature, bpy.context.scene, method="spline" if interpolate else runtime_model)
    finally:
        unregister()
