"""Fill Gaps and Predict Continuation: an armature's keys -> a take as arrays -> one core call -> new keys.

The bpy access lives in :mod:`.keys` and :mod:`.bone_map`, the rules and the
math in motionmae_core: one call per operation
(:func:`motionmae_core.motion.rig_fill.fill_gaps`,
:func:`~motionmae_core.motion.rig_fill.predict_continuation`) decides which
frames get keys and fills them, from Blender values to Blender values. This
module reads, calls and writes; it checks everything and fills before it
writes anything, so a refused request leaves the action exactly as it was.
Frames are Blender's integer frames; row t of every array is frame
``first_frame + t``.

With a model, the bone map and the rest-pose alignment
(:func:`motionmae_core.motion.retarget.align_rest_poses`) say how the bones
drive the model's joints; with spline interpolation (no model), the armature's own bones
are the joints.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from . import bone_map, keys, rigify
from .core import bone_names, engine, retarget, rig_fill, runtime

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
    # on keys held out of the take the model did not improve on its curves: nothing was keyed
    kept_curves: bool = False

    def message(self) -> str:
        if self.predicted:
            return f"Predicted {self.frames} frames on {self.bones} bones in {self.seconds:.2f} s"
        if self.kept_curves:
            return (
                f"Kept your curves in {self.gaps} gaps, nothing keyed: on keys held out of this take the model "
                f"did not improve on them ({self.seconds:.2f} s)"
            )
        return f"Filled {self.gaps} gaps, {self.frames} frames on {self.bones} bones in {self.seconds:.2f} s"


def method_name(model_path: str = "") -> str:
    """What fills the gaps, for the panel: the model file's name, or spline interpolation without one."""
    path = Path(model_path) if model_path else runtime.shipped_model_path()
    return path.name if path is not None else "spline interpolation"


def resolve_method(model_path: str = "", use_model: bool = True):
    """What the engine fills with: spline interpolation where the animator chose it; else the model file
    chosen in the preferences, else the shipped model, else (a build without weights) spline interpolation."""
    if not use_model:
        return "spline"
    path = Path(model_path) if model_path else runtime.shipped_model_path()
    if path is None:
        return "spline"
    if not path.is_file():
        raise MotionMAEError(f"Model file {path} does not exist; choose another in the add-on's preferences")
    try:
        return runtime.load_model(path)
    except ImportError as error:
        raise MotionMAEError(f"This build cannot run model files ({error}); clear the model path") from None
    except (OSError, ValueError) as error:
        raise MotionMAEError(f"Model file {path} could not be loaded: {error}") from None


@dataclass
class ArmatureMotion:
    """An armature's keyed motion on the model's joints over its timeline: the F-curves it was read from
    and the take as arrays (row t is frame ``first_frame + t``)."""

    armature: object
    first_frame: int
    bones: list  # per joint, the bone's name or None
    rotations: list  # per joint, keys.Channels of the bone's rotation, or None (on a Rigify rig: control_channels)
    root_location: keys.Channels
    take: rig_fill.RigTake
    rigify: rigify.RigifyTake | None = None  # a Rigify rig's deform bones: the bones above are what the fill reads
    control_channels: list | None = None  # on a Rigify rig, keys.Channels of each of rigify.channels: what it keys

    @property
    def num_frames(self) -> int:
        return len(self.keyed)

    @property
    def keyed(self) -> np.ndarray:
        return self.take.keyed

    @property
    def known(self) -> np.ndarray:
        return self.take.known

    @property
    def animated(self) -> np.ndarray:
        return self.take.animated

    @cached_property
    def _model_motion(self):
        return rig_fill.model_motion(self.take)

    @property
    def motion(self):
        """The take on the model's skeleton, known where keyed (what the engine fills)."""
        return self._model_motion[0]

    @property
    def curves(self):
        """The F-curves on the model's skeleton: what they give on every frame now, and through fewer keys."""
        return self._model_motion[1]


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
    return _align(armature, rig, method.skeleton, _joint_bones(armature, method.skeleton))


def _joint_bones(armature, skeleton) -> list[str | None]:
    """Per joint of the model's skeleton, the name of the bone that drives it, or None; refused without
    bones for the model's core joints."""
    try:
        bones = bone_map.map_joints_to_bones(skeleton, armature)
    except bone_map.BoneMapError as error:
        raise MotionMAEError(str(error)) from None
    missing = bone_names.missing_core_joints(skeleton.names, skeleton.parents, bones)
    help_text = (
        "pick their bones in the MotionMAE panel's Bone Map (names such as 'mixamorig:LeftUpLeg', "
        "'DEF-thigh.L', 'LeftUpLeg' or 'UpperLeg_L' are found by themselves), or choose Spline Interpolation"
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
    return bones


def _align(armature, rig, skeleton, bones) -> retarget.Retarget:
    joint_bones = [rig.index(bone) if bone else -1 for bone in bones]
    try:
        return retarget.align_rest_poses(rig, skeleton, joint_bones)
    except ValueError as error:
        raise MotionMAEError(f"The bone map of '{armature.name}' does not fit the model: {error}") from None


def _rotation(pose_bone, channels: keys.Channels, frames: np.ndarray) -> rig_fill.BoneRotation:
    return rig_fill.BoneRotation(pose_bone.rotation_mode, channels.values(frames))


def read_armature_motion(armature, scene, method="spline", extra_frames: int = 0) -> ArmatureMotion:
    """Reads the armature's keys over the span from its first to its last key, plus ``extra_frames`` after."""
    _check_armature(armature)
    fcurves = keys.action_fcurves(armature)
    if fcurves is None:
        raise MotionMAEError(f"Action '{armature.animation_data.action.name}' has no keys for '{armature.name}'")
    if not isinstance(method, str) and rigify.is_rigify_rig(armature):
        return _read_rigify_motion(armature, scene, fcurves, method.skeleton, extra_frames)
    mapping = _retarget(armature, fcurves, method)
    rig = mapping.rig
    bones = [rig.names[bone] if bone >= 0 else None for bone in mapping.joint_bones]
    pose_bones = [armature.pose.bones[bone] if bone else None for bone in bones]
    rotations = [
        keys.bone_channels(fcurves, pose_bone, keys.rotation_property(pose_bone)) if pose_bone else None
        for pose_bone in pose_bones
    ]
    own_root_location = keys.bone_channels(fcurves, pose_bones[0], "location")
    travel_bone, root_location = _travel(armature, fcurves, mapping, own_root_location)
    keyed_frames = [rotation.keyed_frames() if rotation else np.zeros(0, np.int64) for rotation in rotations]
    keyed_frames[0] = np.union1d(keyed_frames[0], root_location.keyed_frames())
    all_frames = np.unique(np.concatenate(keyed_frames))
    if len(all_frames) < 2:
        raise MotionMAEError(
            f"'{armature.name}' has keys on {len(all_frames)} frame(s); at least two keyed frames are needed"
        )

    first_frame = int(all_frames[0])
    num_frames = int(all_frames[-1]) - first_frame + 1 + extra_frames
    keyed = np.zeros((num_frames, len(bones)), dtype=bool)
    for joint, frames in enumerate(keyed_frames):
        keyed[frames - first_frame, joint] = True
    animated = np.array([rotation is not None and rotation.is_animated for rotation in rotations])
    animated[0] |= root_location.is_animated

    frames = np.arange(first_frame, first_frame + num_frames)
    # the bones between mapped ones are left alone: their pose on every frame, as Blender evaluates it
    chain_poses = {}
    for bone in sorted({bone for chain in mapping.chains for bone in chain}):
        pose_bone = armature.pose.bones[rig.names[bone]]
        rotation = keys.bone_channels(fcurves, pose_bone, keys.rotation_property(pose_bone))
        location = keys.bone_channels(fcurves, pose_bone, "location").values(frames)
        chain_poses[bone] = (_rotation(pose_bone, rotation, frames), location)
    take = rig_fill.RigTake(
        mapping,
        keyed,
        animated,
        [
            _rotation(pose_bone, rotation, frames) if rotation else None
            for pose_bone, rotation in zip(pose_bones, rotations, strict=True)
        ],
        own_root_location.values(frames),
        chain_poses,
        frame_time=scene.render.fps_base / scene.render.fps,
        name=armature.name,
        travel_bone=travel_bone,
    )
    return ArmatureMotion(armature, first_frame, bones, rotations, root_location, take)


def _travel(armature, fcurves, mapping: retarget.Retarget, root_location: keys.Channels):
    """(travel bone, its location channels): where the root bone's location is not animated, the nearest bone
    above it whose location is (:attr:`rig_fill.RigTake.travel_bone`); else (-1, the root bone's own)."""
    if root_location.is_animated:
        return -1, root_location
    for bone in reversed(mapping.chains[0]):
        location = keys.bone_channels(fcurves, armature.pose.bones[mapping.rig.names[bone]], "location")
        if location.is_animated:
            return bone, location
    return -1, root_location


def _read_rigify_motion(armature, scene, fcurves, skeleton, extra_frames: int) -> ArmatureMotion:
    """:func:`read_armature_motion` on a Rigify rig: the deform bones' evaluated motion, keyed on every frame
    where one of the armature's bones has a key; what is written, its controls (:mod:`.rigify`)."""
    bones = _joint_bones(armature, skeleton)
    all_frames = keys.keyed_frames(fcurves, armature.pose.bones)
    if len(all_frames) < 2:
        raise MotionMAEError(
            f"'{armature.name}' has keys on {len(all_frames)} frame(s); at least two keyed frames are needed"
        )
    first_frame = int(all_frames[0])
    frames = np.arange(first_frame, int(all_frames[-1]) + 1 + extra_frames)
    try:
        read = rigify.read_take(armature, scene, bones, frames)
    except rigify.RigifyError as error:
        raise MotionMAEError(str(error)) from None
    mapping = _align(armature, read.rig, skeleton, read.joint_bones)
    mapped = mapping.mapped
    keyed = np.zeros((len(frames), skeleton.num_joints), dtype=bool)
    keyed[np.ix_(all_frames - first_frame, mapped)] = True

    def pose(bone: int) -> rig_fill.BoneRotation:
        return rig_fill.BoneRotation(rig_fill.QUATERNION, read.quaternions[:, bone])

    chains = sorted({bone for chain in mapping.chains for bone in chain})
    take = rig_fill.RigTake(
        mapping,
        keyed,
        mapped.copy(),
        [pose(bone) if bone >= 0 else None for bone in mapping.joint_bones],
        read.locations[:, mapping.joint_bones[0]],
        {bone: (pose(bone), read.locations[:, bone]) for bone in chains},
        frame_time=scene.render.fps_base / scene.render.fps,
        name=armature.name,
    )
    pose_bones = armature.pose.bones
    channels = [keys.bone_channels(fcurves, pose_bones[c.control], c.property_name) for c in read.channels]
    # no rotation channel per joint: the controls' channels (the torso's location first) carry the joints' keys
    no_rotations = [None] * skeleton.num_joints
    return ArmatureMotion(armature, first_frame, bones, no_rotations, channels[0], take, read, channels)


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
        channels = data.control_channels or [rotation for rotation in data.rotations if rotation] + [data.root_location]
        selected = np.unique(np.concatenate([channel.keyed_frames(selected_only=True) for channel in channels]))
        if len(selected) < 2:
            raise MotionMAEError("Select keys on at least two frames to fill the gaps between them")
        first, last = selected[0], selected[-1]
    else:
        raise MotionMAEError(f"Unknown scope {scope!r}; choose one of {', '.join(SCOPES)}")
    frame = data.first_frame + np.arange(data.num_frames)
    return (frame >= first) & (frame <= last)


def _bone_rows(data: ArmatureMotion, selected_bones_only: bool) -> np.ndarray:
    """(J,) the joints whose bones may get keys: animated ones, and only selected ones if asked (on a Rigify
    rig, a joint whose keys a selected control carries)."""
    pose_bones = data.armature.pose.bones

    def selected(joint: int) -> bool:
        bones = data.rigify.controls_of(joint) if data.rigify is not None else [data.bones[joint]]
        return any(keys.is_selected(pose_bones[bone]) for bone in bones if bone)

    return np.array(
        [
            bool(data.animated[joint]) and (not selected_bones_only or selected(joint))
            for joint in range(len(data.bones))
        ]
    )


def _fill(data: ArmatureMotion, operation, *arguments, progress: Progress | None) -> rig_fill.RigFill:
    try:
        return operation(data.take, *arguments, progress=progress)
    except engine.FillError as error:
        # the engine counts frames from the start of the arrays it was given
        raise MotionMAEError(
            f"Cannot fill '{data.armature.name}': {error} (frame 0 there is frame {data.first_frame} of the scene)"
        ) from None


def _progress_halves(data: ArmatureMotion, progress: Progress | None) -> tuple[Progress | None, Progress | None]:
    """Where keying takes a while too (a Rigify rig's controls, posed frame by frame), the fill tells the first
    half of the progress and the keying the second; else the fill all of it."""
    if progress is None or data.rigify is None:
        return progress, None
    return (lambda share: progress(share / 2)), (lambda share: progress(0.5 + share / 2))


def _write(data: ArmatureMotion, filled: rig_fill.RigFill, style: keys.KeyStyle, scene, progress=None) -> None:
    """Keys the filled values on the frames the fill says, leaving each joint's keyed frames as they were."""
    if data.rigify is not None:
        _write_rigify_controls(data, filled, style, scene, progress)
        return
    frames, write = data.first_frame + np.arange(data.num_frames), filled.write
    for joint, rotation in enumerate(data.rotations):
        rows = write[:, joint]
        if rows.any() and rotation is not None and rotation.is_animated:
            keyed = frames[data.keyed[:, joint]]
            keys.insert_keys(rotation, frames[rows], filled.rotations[joint][rows], style, keyed)
    if write[:, 0].any() and data.root_location.is_animated:
        keyed = frames[data.keyed[:, 0]]
        keys.insert_keys(data.root_location, frames[write[:, 0]], filled.root_locations[write[:, 0]], style, keyed)


def _write_rigify_controls(
    data: ArmatureMotion, filled: rig_fill.RigFill, style: keys.KeyStyle, scene, progress
) -> None:
    """:func:`_write` on a Rigify rig: its controls keyed so that the deform bones take the filled pose, each
    channel where any joint it carries gets keys."""
    read, mapping, write = data.rigify, data.take.mapping, filled.write
    # the filled pose where it is written, the take's elsewhere: a control keyed in armature space (a hand's IK
    # control) must reach its bone's place on the rig as the unwritten bones above it stay
    quaternions, locations = read.quaternions.copy(), read.locations.copy()
    for joint, values in enumerate(filled.rotations):
        if values is not None:
            written = write[:, joint]
            quaternions[written, mapping.joint_bones[joint]] = values[written]
    locations[write[:, 0], mapping.joint_bones[0]] = filled.root_locations[write[:, 0]]
    rows = write.any(axis=1)
    frames = data.first_frame + np.arange(data.num_frames)
    targets = retarget.basis_to_pose(read.rig, quaternions[rows], locations[rows])
    try:
        solved = rigify.solve_controls(scene, read, frames[rows], targets, progress)
    except rigify.RigifyError as error:
        raise MotionMAEError(str(error)) from None
    for control, channels, values in zip(read.channels, data.control_channels, solved, strict=True):
        joints = list(control.joints)
        written = write[rows][:, joints].any(axis=1)
        if written.any():
            keyed = frames[data.keyed[:, joints].any(axis=1)]
            keys.insert_keys(channels, frames[rows][written], values[written], style, keyed)


def fill_gaps(
    armature,
    scene,
    *,
    scope="ALL",
    selected_bones_only=False,
    key_step=1,
    method="spline",
    style=DEFAULT_STYLE,
    progress: Progress | None = None,
) -> FillReport:
    """Fills every gap between keys of ``armature``'s action within ``scope`` (one of :data:`SCOPES`);
    ``progress`` is told the share of the model's windows filled so far."""
    start = time.perf_counter()
    data = read_armature_motion(armature, scene, method)
    in_scope, writable = _scope_rows(data, scope, scene), _bone_rows(data, selected_bones_only)
    fill_progress, write_progress = _progress_halves(data, progress)
    try:
        filled = _fill(data, rig_fill.fill_gaps, method, in_scope, writable, key_step, progress=fill_progress)
    except rig_fill.NothingToWrite as error:
        raise MotionMAEError(f"No gaps to fill on '{armature.name}' ({scope.lower()} scope): {error}") from None
    if filled.kept_curves:  # the fill is what the curves already give: the animator's keys stay as they are
        return FillReport(gaps=filled.gaps, frames=0, bones=0, seconds=time.perf_counter() - start, kept_curves=True)
    _write(data, filled, style, scene, write_progress)
    return FillReport(
        gaps=filled.gaps,
        frames=int(filled.write.any(axis=1).sum()),
        bones=int(filled.write.any(axis=0).sum()),
        seconds=time.perf_counter() - start,
    )


def predict_continuation(
    armature,
    scene,
    *,
    num_frames,
    selected_bones_only=False,
    key_step=1,
    method="spline",
    style=DEFAULT_STYLE,
    progress: Progress | None = None,
) -> FillReport:
    """Writes ``num_frames`` frames of motion after the last key of ``armature``'s action; ``progress``
    as in :func:`fill_gaps`."""
    start = time.perf_counter()
    if num_frames < 1:
        raise MotionMAEError("Predict at least one frame")
    data = read_armature_motion(armature, scene, method, extra_frames=num_frames)
    writable = _bone_rows(data, selected_bones_only)
    fill_progress, write_progress = _progress_halves(data, progress)
    try:
        filled = _fill(
            data, rig_fill.predict_continuation, method, num_frames, writable, key_step, progress=fill_progress
        )
    except rig_fill.NothingToWrite:
        raise MotionMAEError(f"No keyed bones of '{armature.name}' to continue (check the bone selection)") from None
    _write(data, filled, style, scene, write_progress)
    return FillReport(
        gaps=filled.gaps,
        frames=int(filled.write.any(axis=1).sum()),
        bones=int(filled.write.any(axis=0).sum()),
        seconds=time.perf_counter() - start,
        predicted=True,
    )
