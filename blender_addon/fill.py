"""Fill Gaps and Predict Continuation: an armature's keys -> arrays -> the engine -> new keys.

The bpy access lives in :mod:`.keys` and :mod:`.bone_map`, the math in
motionmae_core; this module puts them together. It checks everything and
runs the engine before it writes anything, so a refused request leaves the
action exactly as it was. Frames are Blender's integer frames; row t of every
array is frame ``first_frame + t``.

With a model, the armature's keys are converted to the model's skeleton
through the bone map and the rest-pose alignment
(:func:`motionmae_core.retarget.align_rest_poses`), filled there and
converted back; with interpolation, the armature's own bones are the joints.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import bone_map, keys
from .core import bone_names, engine, load_model, retarget, rotations, shipped_weights
from .core import skeleton as core_skeleton

SCOPES = ("ALL", "PREVIEW", "SELECTED")
DEFAULT_STYLE = keys.KeyStyle()
Progress = Callable[[float], None]  # told the share of the work done, 0 to 1


class MotionMAEError(Exception):
    """A request the add-on refuses; the message tells the animator why."""


@dataclass(frozen=True)
class FillReport:
    gaps: int
    frames: int
    bones: int
    seconds: float
    predicted: bool = False

    def message(self) -> str:
        if self.predicted:
            return f"Predicted {self.frames} frames on {self.bones} bones in {self.seconds:.2f} s"
        return f"Filled {self.gaps} gaps, {self.frames} frames on {self.bones} bones in {self.seconds:.2f} s"


def method_name(model_path: str = "") -> str:
    """What fills the gaps, for the panel: the model file's name, or interpolation without one."""
    path = Path(model_path) if model_path else shipped_weights()
    return path.name if path is not None else "interpolation"


def resolve_method(model_path: str = "", use_model: bool = True):
    """What the engine fills with: interpolation where the animator chose it; else the model file chosen
    in the preferences, else the shipped model, else (a build without weights) interpolation."""
    if not use_model:
        return "interpolation"
    path = Path(model_path) if model_path else shipped_weights()
    if path is None:
        return "interpolation"
    if not path.is_file():
        raise MotionMAEError(f"Model file {path} does not exist; choose another in the add-on's preferences")
    try:
        return load_model(path)
    except ImportError as error:
        raise MotionMAEError(f"This build cannot run model files ({error}); clear the model path") from None
    except (OSError, ValueError) as error:
        raise MotionMAEError(f"Model file {path} could not be loaded: {error}") from None


@dataclass
class ArmatureMotion:
    """An armature's keyed motion on the model's joints, as arrays over its timeline."""

    armature: object
    first_frame: int
    bones: list  # per joint, the bone's name or None
    rotations: list  # per joint, keys.Channels of the bone's rotation, or None
    root_location: keys.Channels
    animated: np.ndarray  # (J,) the joint's bone has keys (the root's: on rotation or location)
    keyed: np.ndarray  # (T, J) a key on the joint's rotation (the root's: rotation or location)
    known: np.ndarray  # (T, J) what the engine keeps: keyed frames, every frame of an unkeyed or missing bone
    rotation_values: list  # per joint, the rotation property's values (T, C) on known frames
    mapping: object  # retarget.Retarget: which bones drive which joints, and their rest alignment
    bone_quaternions: np.ndarray  # (T, N, 4) the rig's bone rotations: mapped bones' on known frames, chains' on all
    bone_locations: np.ndarray  # (T, N, 3) likewise for locations: the root bone's and its chain's
    motion: object  # core_skeleton.Motion in the model's axes
    curves: object  # core_skeleton.Motion: what the F-curves give on every frame now, in the model's axes

    @property
    def num_frames(self) -> int:
        return len(self.keyed)


def _check_armature(armature) -> None:
    if armature is None or armature.type != "ARMATURE":
        raise MotionMAEError("Select an armature: the active object is not one")
    if not armature.data.bones:
        raise MotionMAEError(f"Armature '{armature.name}' has no bones")
    animation = armature.animation_data
    if animation is not None and animation.action is None and keys.has_nla_strips(animation):
        raise MotionMAEError(
            f"Armature '{armature.name}' has no action to fill, only NLA strips: in the NLA editor, select "
            "the strip to fill and press Tab to tweak its action, then fill again"
        )
    if animation is None or animation.action is None:
        raise MotionMAEError(f"Armature '{armature.name}' has no action: key a few poses first")
    action = animation.action
    if not keys.is_editable(action):
        source = f" from '{action.library.filepath}'" if action.library is not None else ""
        raise MotionMAEError(
            f"Action '{action.name}' is linked{source} and cannot be changed here: make it local "
            "(Object > Relations > Make Local) or fill it in the file it comes from"
        )


def model_joints(method) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """(names, parents) of the joints a bone map is for: the model's, or the shipped model's skeleton."""
    if isinstance(method, str):
        return bone_names.BANDAI_NAMCO_2_JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS
    return method.skeleton.names, tuple(int(parent) for parent in method.skeleton.parents)


def _retarget(armature, fcurves, method):
    """How the armature's bones drive the joints the fill works on."""
    rig = bone_map.armature_rig(armature)
    if isinstance(method, str):
        skeleton = bone_map.armature_skeleton(armature, fcurves)
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (skeleton.num_joints, 1))
        return retarget.Retarget(rig, skeleton, [rig.index(name) for name in skeleton.names], identity)
    skeleton = method.skeleton
    try:
        bones = bone_map.map_joints_to_bones(skeleton, armature)
    except bone_map.BoneMapError as error:
        raise MotionMAEError(str(error)) from None
    missing = bone_names.missing_core_joints(skeleton.names, skeleton.parents, bones)
    help_text = (
        "pick their bones in the MotionMAE panel's Bone Map (names such as 'mixamorig:LeftUpLeg', "
        "'DEF-thigh.L', 'LeftUpLeg' or 'UpperLeg_L' are found by themselves), or choose Interpolation"
    )
    if bones[0] is None:
        others = [name for name in missing if name != skeleton.names[0]]
        raise MotionMAEError(
            f"No bone of '{armature.name}' maps to the model's root joint '{skeleton.names[0]}'"
            + (f" nor to the core joints {', '.join(others)}" if others else "")
            + f": {help_text}; the model knows the joints {', '.join(skeleton.names)}"
        )
    if missing:
        mapped = sum(bone is not None for bone in bones)
        raise MotionMAEError(
            f"Only {mapped} of the model's {skeleton.num_joints} joints map to bones of '{armature.name}', "
            f"not the core joints {', '.join(missing)}: {help_text}"
        )
    joint_bones = [rig.index(bone) if bone else -1 for bone in bones]
    try:
        return retarget.align_rest_poses(rig, skeleton, joint_bones)
    except ValueError as error:
        raise MotionMAEError(f"The bone map of '{armature.name}' does not fit the model: {error}") from None


def _pose_quaternions(pose_bone, values: np.ndarray) -> np.ndarray:
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        return values
    if mode == "AXIS_ANGLE":
        return retarget.blender_axis_angle_to_quaternion(values)
    return retarget.blender_euler_to_quaternion(values, mode)


def read_armature_motion(armature, scene, method="interpolation", extra_frames: int = 0) -> ArmatureMotion:
    """Reads the armature's keys over the span from its first to its last key, plus ``extra_frames`` after."""
    _check_armature(armature)
    fcurves = keys.action_fcurves(armature)
    if fcurves is None:
        raise MotionMAEError(f"Action '{armature.animation_data.action.name}' has no keys for '{armature.name}'")
    mapping = _retarget(armature, fcurves, method)
    rig, skeleton = mapping.rig, mapping.skeleton
    bones = [rig.names[bone] if bone >= 0 else None for bone in mapping.joint_bones]
    pose_bones = [armature.pose.bones[bone] if bone else None for bone in bones]
    rotations = [
        keys.bone_channels(fcurves, pose_bone, keys.rotation_property(pose_bone)) if pose_bone else None
        for pose_bone in pose_bones
    ]
    root_location = keys.bone_channels(fcurves, pose_bones[0], "location")
    keyed_frames = [rotation.keyed_frames() if rotation else np.zeros(0, np.int64) for rotation in rotations]
    keyed_frames[0] = np.union1d(keyed_frames[0], root_location.keyed_frames())
    all_frames = np.unique(np.concatenate(keyed_frames))
    if len(all_frames) < 2:
        raise MotionMAEError(
            f"'{armature.name}' has keys on {len(all_frames)} frame(s); at least two keyed frames are needed"
        )

    first_frame = int(all_frames[0])
    num_frames = int(all_frames[-1]) - first_frame + 1 + extra_frames
    num_joints = len(bones)
    keyed = np.zeros((num_frames, num_joints), dtype=bool)
    for joint, frames in enumerate(keyed_frames):
        keyed[frames - first_frame, joint] = True
    animated = np.array([rotation is not None and rotation.is_animated for rotation in rotations])
    animated[0] |= root_location.is_animated
    # a bone that is never keyed holds its pose throughout, and a joint without a bone its reference pose
    known = keyed | ~animated

    frames = np.arange(first_frame, first_frame + num_frames)
    bone_quaternions = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (num_frames, len(rig.names), 1))
    bone_locations = np.zeros((num_frames, len(rig.names), 3))
    rotation_values = []
    for joint, (pose_bone, rotation) in enumerate(zip(pose_bones, rotations, strict=True)):
        if rotation is None:
            rotation_values.append(None)
            continue
        rows = known[:, joint]
        values = np.zeros((num_frames, len(rotation.fcurves)))
        values[rows] = rotation.values(frames[rows])
        bone_quaternions[rows, mapping.joint_bones[joint]] = _pose_quaternions(pose_bone, values[rows])
        rotation_values.append(values)
    root_rows = known[:, 0]
    bone_locations[root_rows, mapping.joint_bones[0]] = root_location.values(frames[root_rows])
    # the bones between mapped ones are left alone: their pose on every frame, as Blender evaluates it
    for bone in sorted({bone for chain in mapping.chains for bone in chain}):
        pose_bone = armature.pose.bones[rig.names[bone]]
        rotation = keys.bone_channels(fcurves, pose_bone, keys.rotation_property(pose_bone))
        bone_quaternions[:, bone] = _pose_quaternions(pose_bone, rotation.values(frames))
        bone_locations[:, bone] = keys.bone_channels(fcurves, pose_bone, "location").values(frames)

    # what the animator's curves give between the keys, for the engine to fall back on
    curve_quaternions, curve_locations = bone_quaternions.copy(), bone_locations.copy()
    for joint, (pose_bone, rotation) in enumerate(zip(pose_bones, rotations, strict=True)):
        if rotation is not None and animated[joint]:
            values = rotation.values(frames)
            curve_quaternions[:, mapping.joint_bones[joint]] = _pose_quaternions(pose_bone, values)
    curve_locations[:, mapping.joint_bones[0]] = root_location.values(frames)

    frame_time = scene.render.fps_base / scene.render.fps
    root_positions, local_quaternions = retarget.rig_to_model(mapping, bone_quaternions, bone_locations)
    motion = core_skeleton.Motion(skeleton, root_positions, local_quaternions, frame_time, name=armature.name)
    curves = core_skeleton.Motion(
        skeleton, *retarget.rig_to_model(mapping, curve_quaternions, curve_locations), frame_time, name=armature.name
    )
    return ArmatureMotion(
        armature,
        first_frame,
        bones,
        rotations,
        root_location,
        animated,
        keyed,
        known,
        rotation_values,
        mapping,
        bone_quaternions,
        bone_locations,
        motion,
        curves,
    )


def _between_keys(keyed: np.ndarray) -> np.ndarray:
    """(T, J): frames strictly between a joint's first and last key that hold no key."""
    count = np.cumsum(keyed, axis=0)
    return ~keyed & (count > 0) & (count < count[-1])


def _every_nth_after_key(keyed: np.ndarray, step: int) -> np.ndarray:
    """(T, J): frames a whole number of ``step`` frames after the joint's latest key."""
    frame = np.arange(len(keyed))[:, None]
    previous_key = np.maximum.accumulate(np.where(keyed, frame, -1), axis=0)
    return (frame - previous_key) % step == 0


def _scope_rows(data: ArmatureMotion, scope: str, scene) -> np.ndarray:
    """(T,) the frames the scope lets the fill write."""
    rows = np.ones(data.num_frames, dtype=bool)
    if scope == "ALL":
        return rows
    if scope == "PREVIEW":
        if not scene.use_preview_range:
            raise MotionMAEError("The scene has no preview range: set one, or fill all gaps")
        first, last = scene.frame_preview_start, scene.frame_preview_end
    elif scope == "SELECTED":
        channels = [rotation for rotation in data.rotations if rotation] + [data.root_location]
        selected = np.unique(np.concatenate([channel.keyed_frames(selected_only=True) for channel in channels]))
        if len(selected) < 2:
            raise MotionMAEError("Select keys on at least two frames to fill the gaps between them")
        first, last = selected[0], selected[-1]
    else:
        raise MotionMAEError(f"Unknown scope {scope!r}; choose one of {', '.join(SCOPES)}")
    frame = data.first_frame + np.arange(data.num_frames)
    return (frame >= first) & (frame <= last)


def _bone_rows(data: ArmatureMotion, selected_bones_only: bool) -> np.ndarray:
    """(J,) the joints whose bones may get keys: animated ones, and only selected ones if asked."""
    pose_bones = data.armature.pose.bones
    return np.array(
        [
            bool(data.animated[joint]) and (not selected_bones_only or keys.is_selected(pose_bones[bone]))
            for joint, bone in enumerate(data.bones)
        ]
    )


def _run_engine(data: ArmatureMotion, method, fallback=None, progress: Progress | None = None):
    windows_done, windows = 0, engine.windows_to_fill(data.motion, data.known, method)

    def count(filled_windows: int) -> None:
        nonlocal windows_done
        windows_done += filled_windows
        progress(windows_done / windows)

    try:
        return engine.fill_motion(data.motion, data.known, method, fallback, count if progress and windows else None)
    except engine.FillError as error:
        # the engine counts frames from the start of the arrays it was given
        raise MotionMAEError(
            f"Cannot fill '{data.armature.name}': {error} (frame 0 there is frame {data.first_frame} of the scene)"
        ) from None


def _write(data: ArmatureMotion, filled, write: np.ndarray, style: keys.KeyStyle) -> None:
    """Writes the filled motion's values as keys on the frames ``write`` (T, J) marks, leaving the pose on
    each joint's keyed frames as it was."""
    pose_quaternions, locations = retarget.model_to_rig(
        data.mapping, filled.root_positions, filled.local_quaternions, data.bone_quaternions, data.bone_locations
    )
    frames = data.first_frame + np.arange(data.num_frames)
    euler_joints: dict[str, list[int]] = {}
    for joint, rotation in enumerate(data.rotations):
        if not write[:, joint].any() or not rotation.is_animated:
            continue
        mode = rotation.pose_bone.rotation_mode
        if mode in retarget.BLENDER_EULER_MODES:
            euler_joints.setdefault(mode, []).append(joint)
            continue
        values = rotations.remove_quaternion_sign_flips(pose_quaternions[:, joint], keep=data.keyed[:, joint])
        if mode == "AXIS_ANGLE":
            values = retarget.quaternion_to_blender_axis_angle(values)
        keyed = frames[data.keyed[:, joint]]
        keys.insert_keys(rotation, frames[write[:, joint]], values[write[:, joint]], style, keyed)
    for mode, joints in euler_joints.items():
        # each Euler key must be compatible with the key before it, keyed or new, to keep the curves smooth
        keyed_values = np.stack([data.rotation_values[joint] for joint in joints], axis=1)
        euler = retarget.quaternion_to_blender_euler(
            pose_quaternions[:, joints], mode, keyed_values, data.keyed[:, joints]
        )
        for column, joint in enumerate(joints):
            rows, keyed = write[:, joint], frames[data.keyed[:, joint]]
            keys.insert_keys(data.rotations[joint], frames[rows], euler[rows, column], style, keyed)
    if write[:, 0].any() and data.root_location.is_animated:
        keyed = frames[data.keyed[:, 0]]
        keys.insert_keys(data.root_location, frames[write[:, 0]], locations[write[:, 0]], style, keyed)


def _count_runs(rows: np.ndarray) -> int:
    return int(np.count_nonzero(rows[1:] & ~rows[:-1]) + rows[0]) if len(rows) else 0


def fill_gaps(
    armature,
    scene,
    *,
    scope="ALL",
    selected_bones_only=False,
    key_step=1,
    method="interpolation",
    style=DEFAULT_STYLE,
    progress: Progress | None = None,
) -> FillReport:
    """Fills every gap between keys of ``armature``'s action within ``scope`` (one of :data:`SCOPES`);
    ``progress`` is told the share of the model's windows filled so far."""
    start = time.perf_counter()
    data = read_armature_motion(armature, scene, method)
    gaps = _between_keys(data.keyed) & _scope_rows(data, scope, scene)[:, None] & _bone_rows(data, selected_bones_only)
    if not gaps.any():
        raise MotionMAEError(f"No gaps to fill on '{armature.name}' ({scope.lower()} scope): every frame is keyed")
    write = gaps & _every_nth_after_key(data.keyed, key_step)
    # between keys, the model's fill leans towards the curves the animator has where it does worse on held-out keys
    filled = _run_engine(data, method, fallback=data.curves, progress=progress)
    _write(data, filled, write, style)
    return FillReport(
        gaps=_count_runs(gaps.any(axis=1)),
        frames=int(write.any(axis=1).sum()),
        bones=int(write.any(axis=0).sum()),
        seconds=time.perf_counter() - start,
    )


def predict_continuation(
    armature,
    scene,
    *,
    num_frames,
    selected_bones_only=False,
    key_step=1,
    method="interpolation",
    style=DEFAULT_STYLE,
    progress: Progress | None = None,
) -> FillReport:
    """Writes ``num_frames`` frames of motion after the last key of ``armature``'s action; ``progress``
    as in :func:`fill_gaps`."""
    start = time.perf_counter()
    if num_frames < 1:
        raise MotionMAEError("Predict at least one frame")
    data = read_armature_motion(armature, scene, method, extra_frames=num_frames)
    after_last_key = np.arange(data.num_frames) >= data.num_frames - num_frames
    steps = (np.arange(data.num_frames) - (data.num_frames - num_frames - 1)) % key_step == 0
    write = (after_last_key & steps)[:, None] & _bone_rows(data, selected_bones_only)
    if not write.any():
        raise MotionMAEError(f"No keyed bones of '{armature.name}' to continue (check the bone selection)")
    filled = _run_engine(data, method, progress=progress)
    _write(data, filled, write, style)
    return FillReport(
        gaps=1,
        frames=int(write.any(axis=1).sum()),
        bones=int(write.any(axis=0).sum()),
        seconds=time.perf_counter() - start,
        predicted=True,
    )
