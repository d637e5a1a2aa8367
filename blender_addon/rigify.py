"""Rigs that Rigify generates: the fill reads their deform bones and keys their FK controls.

A generated Rigify rig (its armature has Rigify's ``rig_id``) moves its
deform bones (``DEF-``) through constraints, from mechanism bones that follow
the controls the animator keys; the deform bones have no keys of their own.
So the take is read from Blender's evaluation: on every frame of it
(``scene.frame_set``) the deform bones' poses become the rotations and
locations that would put bones without constraints there
(:func:`retarget.pose_to_basis` on :func:`retarget.deform_rig`), a take like
any other rig's, keyed where any bone of the armature has a key. A limb bone
split in twist segments is read on its original (``ORG-upper_arm.L``), which
turns with its FK control twist and all, where the segments share the twist.

Writing goes the other way. On each frame to key, the FK controls of
:data:`FK_CONTROLS` are turned, those higher in the rig first, each by the
turn that takes its deform bone's evaluated rotation to the fill's, and
``torso`` is moved by what the hips' deform bone is off; Blender's own
evaluation (``view_layer.update``) in between carries each turn through the
rig's constraints, whatever they are. The limbs must be in FK (Rigify's
IK-FK switch at 1.0): a deform bone that does not follow its control is
refused before anything is keyed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion

from . import keys
from .bone_map import armature_rig
from .core import retarget

ROOT_CONTROL = "torso"  # moves the whole rig: the hips' location
ORIGINAL_PREFIX = "ORG-"
# per deform bone, by its name without "DEF-" and side: the FK control an animator turns it with
FK_CONTROLS = {
    "spine": "spine_fk",  # the pelvis; Rigify's lower spine hangs down from the torso's pivot
    "spine.001": "spine_fk.001",
    "spine.002": "spine_fk.002",
    "spine.003": "spine_fk.003",
    "spine.004": "neck",
    "spine.006": "head",
    "shoulder": "shoulder",
    "upper_arm": "upper_arm_fk",
    "forearm": "forearm_fk",
    "hand": "hand_fk",
    "thigh": "thigh_fk",
    "shin": "shin_fk",
    "foot": "foot_fk",
    "toe": "toe_fk",
}
_SIDE = re.compile(r"(\.[LR])?$")
# a bone this far (degrees) from the fill's rotation once its control is keyed does not follow it
FOLLOW_TOLERANCE = 0.5
# rounds of turns over all the controls: one is exact where each bone follows its control alone; Rigify's lower
# spine, which hangs from the torso's pivot, passes a little of the pelvis' twist to the bone above it
SWEEPS = 4


class RigifyError(Exception):
    """The rig's controls cannot key the fill; the message says why."""


def is_rigify_rig(armature) -> bool:
    """A rig Rigify generated, with its controls (a deform-only copy of one is keyed as any rig is)."""
    return armature.data.get("rig_id") is not None and ROOT_CONTROL in armature.pose.bones


def control_name(bone: str) -> str | None:
    """The FK control that turns a deform bone or its original (``DEF-thigh.L``, ``ORG-thigh.L`` ->
    ``thigh_fk.L``), or None."""
    base = bone.removeprefix("DEF-").removeprefix("ORG-")
    side = _SIDE.search(base).group(0)
    control = FK_CONTROLS.get(base.removesuffix(side) if side else base)
    return control + side if control else None


@dataclass
class RigifyTake:
    """A Rigify rig's motion over a take, on its deform bones (the limbs' on their originals, ``ORG-``):
    their rig, their values on every frame (as the controls' curves pose them) and, per joint, its bone and
    the control that keys it (None without a bone)."""

    armature: object
    rig: retarget.Rig  # the bones read, each hanging from the one it follows
    quaternions: np.ndarray  # (T, N, 4) per frame, per bone
    locations: np.ndarray  # (T, N, 3)
    joint_bones: list[str | None]
    controls: list[str | None]


def evaluated_poses(armature, scene, bones, frames) -> np.ndarray:
    """(len(frames), len(bones), 4, 4) the bones' armature-space poses as Blender evaluates them."""
    pose_bones = [armature.pose.bones[name] for name in bones]
    poses = np.empty((len(frames), len(bones), 4, 4))
    current = scene.frame_current
    try:
        for row, frame in enumerate(frames):
            scene.frame_set(int(frame))
            for column, pose_bone in enumerate(pose_bones):
                poses[row, column] = pose_bone.matrix
    finally:
        scene.frame_set(current)
    return poses


def _segment_of(rig: retarget.Rig, deform_bone: str) -> str | None:
    """For a deform bone that is a segment of a limb bone split for its twist (``DEF-upper_arm.L``,
    ``DEF-upper_arm.L.001``), the limb bone's original (``ORG-upper_arm.L``); else None. Rigify's spine
    bones are numbered the same way but each has an original of its own."""
    base = deform_bone.removeprefix("DEF-")
    stem, dot, number = base.rpartition(".")
    if dot and number.isdigit() and ORIGINAL_PREFIX + base not in rig.names and ORIGINAL_PREFIX + stem in rig.names:
        return ORIGINAL_PREFIX + stem  # a later segment
    if f"DEF-{base}.001" in rig.names and f"{ORIGINAL_PREFIX}{base}.001" not in rig.names:
        return ORIGINAL_PREFIX + base if ORIGINAL_PREFIX + base in rig.names else None
    return None


def _followed_bones(rig: retarget.Rig, tree: retarget.Rig) -> tuple[retarget.Rig, dict[str, str]]:
    """The deform bones' tree ``tree`` with each limb bone split in twist segments standing as its original
    (which turns with the FK control as a whole, twist and all, where the segments share the twist);
    returns it and what each deform bone of ``tree`` is in it."""
    standing, kept, parents = {}, [], []
    for bone, parent in enumerate(tree.parents):
        name = tree.names[bone]
        segment = _segment_of(rig, name)
        standing[name] = segment or name
        if standing[name] in kept:
            continue  # a later segment: its limb bone stands for it
        kept.append(standing[name])
        parents.append(kept.index(standing[tree.names[parent]]) if parent >= 0 else -1)
    indices = [rig.index(name) for name in kept]
    followed = retarget.Rig(kept, parents, rig.rest_matrices[indices], rig.tails[indices], rig.world_matrix)
    return followed, standing


def read_take(armature, scene, joint_bones: list[str | None], frames: np.ndarray) -> RigifyTake:
    """The originals of the deform bones of ``joint_bones`` (per joint, a bone's name or None) and those above
    them on ``frames``, with the control of each joint's bone."""
    mapped = [bone for bone in joint_bones if bone]
    rig = armature_rig(armature)
    try:
        followed, standing = _followed_bones(rig, retarget.deform_rig(rig, mapped))
    except ValueError as error:
        raise RigifyError(f"Rigify rig '{armature.name}': {error}; map the model's joints to its DEF- bones") from None
    joint_bones = [standing[bone] if bone else None for bone in joint_bones]
    controls = [control_name(bone) if bone else None for bone in joint_bones]
    missing = [bone for bone, control in zip(joint_bones, controls, strict=True) if bone and control is None]
    missing += [control for control in controls if control and control not in armature.pose.bones]
    if missing:
        raise RigifyError(f"Rigify rig '{armature.name}' has no FK control for {', '.join(missing)}")
    quaternions, locations = retarget.pose_to_basis(followed, evaluated_poses(armature, scene, followed.names, frames))
    return RigifyTake(armature, followed, quaternions, locations, list(joint_bones), controls)


def _levels(armature, controls: list[str]) -> list[list[str]]:
    """The controls grouped by how many of the others are above them, the highest first."""
    pose_bones = armature.pose.bones
    chosen = set(controls)
    depth = {name: sum(parent.name in chosen for parent in pose_bones[name].parent_recursive) for name in controls}
    return [[name for name in controls if depth[name] == level] for level in range(max(depth.values()) + 1)]


def _rotation(matrix) -> np.ndarray:
    axes = np.array(matrix)[:3, :3]
    return axes / np.linalg.norm(axes, axis=0)


def _turn(armature, control: str, bone: str, target: np.ndarray) -> None:
    """Turns ``control`` (in armature space, about its head) by what the bone it turns is off ``target``."""
    pose_bones = armature.pose.bones
    turn = target[:3, :3] @ _rotation(pose_bones[bone].matrix).T
    matrix = np.array(pose_bones[control].matrix)
    matrix[:3, :3] = turn @ matrix[:3, :3]
    pose_bones[control].matrix = Matrix(matrix.tolist())


def _move_root(armature, root_bone: str, target_head: np.ndarray) -> None:
    pose_bones = armature.pose.bones
    matrix = np.array(pose_bones[ROOT_CONTROL].matrix)
    matrix[:3, 3] += target_head - np.array(pose_bones[root_bone].matrix)[:3, 3]
    pose_bones[ROOT_CONTROL].matrix = Matrix(matrix.tolist())


def _degrees_off(pose_bone, target: np.ndarray, twist: bool = True) -> float:
    """Degrees between the bone's evaluated rotation and the target pose's, or with ``twist=False`` between
    their directions alone (Rigify's spine shares a twist between neighbouring bones: one may be out of
    reach where the direction is not)."""
    reached, wanted = _rotation(pose_bone.matrix), target[:3, :3] / np.linalg.norm(target[:3, :3], axis=0)
    cosine = (np.trace(reached.T @ wanted) - 1.0) / 2.0 if twist else reached[:, 1] @ wanted[:, 1]
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def _rotation_value(pose_bone) -> tuple[float, ...]:
    return tuple(getattr(pose_bone, keys.rotation_property(pose_bone)))


def _rotation_values(pose_bone, reference) -> tuple[float, ...]:
    """The control's basis rotation in its rotation mode, on the side of ``reference`` (a value it had) so
    that the curves through old and new keys stay continuous."""
    basis = pose_bone.matrix_basis
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        quaternion = basis.to_quaternion()
        if quaternion.dot(Quaternion(reference)) < 0.0:
            quaternion.negate()
        return tuple(quaternion)
    if mode == "AXIS_ANGLE":
        axis, angle = basis.to_quaternion().to_axis_angle()
        return (angle, *axis)
    return tuple(basis.to_euler(mode, Euler(reference)))


def solve_controls(scene, take: RigifyTake, frames, targets: np.ndarray, progress=None):
    """Poses the controls on each of ``frames`` so that the bones they turn reach ``targets`` (F, N, 4, 4),
    armature-space poses of ``take.rig``'s bones; returns per joint its control's rotation values (F, C)
    in the control's mode (None without a control) and the root control's locations (F, 3), and leaves
    the rig as it was; ``progress`` is told the share of the frames done."""
    armature, rig = take.armature, take.rig
    pose_bones = armature.pose.bones
    joints = [joint for joint, control in enumerate(take.controls) if control]
    follows = {take.controls[joint]: take.joint_bones[joint] for joint in joints}  # control -> the bone it turns
    levels = _levels(armature, list(follows))
    root_bone = take.joint_bones[0]
    saved = {name: pose_bones[name].matrix_basis.copy() for name in [ROOT_CONTROL, *follows]}
    values = {joint: [] for joint in joints}
    locations, not_following = [], set()
    current = scene.frame_current
    try:
        for row, frame in enumerate(frames):
            scene.frame_set(int(frame))
            # each control's value before the turns (its curve's there): new values take its side, for continuity
            before = {joint: _rotation_value(pose_bones[take.controls[joint]]) for joint in joints}
            target = dict(zip(rig.names, targets[row], strict=True))
            previous = np.full(len(follows), np.inf)
            for _ in range(SWEEPS):
                for level in levels:
                    for control in level:
                        _turn(armature, control, follows[control], target[follows[control]])
                    # the turns above may have moved the hips; the torso carries them back
                    _move_root(armature, root_bone, target[root_bone][:3, 3])
                    bpy.context.view_layer.update()
                errors = np.array([_degrees_off(pose_bones[bone], target[bone]) for bone in follows.values()])
                if errors.max() < FOLLOW_TOLERANCE or np.abs(errors - previous).max() < FOLLOW_TOLERANCE / 5:
                    break  # there, or as near as the rig goes
                previous = errors
            not_following.update(
                control
                for control, bone in follows.items()
                if _degrees_off(pose_bones[bone], target[bone], twist=False) > FOLLOW_TOLERANCE
            )
            for joint in joints:
                control = pose_bones[take.controls[joint]]
                values[joint].append(_rotation_values(control, before[joint]))
                # the same rotation, on the side just chosen: the next frame's turns start from it
                setattr(control, keys.rotation_property(control), values[joint][-1])
            locations.append(tuple(pose_bones[ROOT_CONTROL].location))
            if progress is not None:
                progress((row + 1) / len(frames))
    finally:
        for name, basis in saved.items():
            pose_bones[name].matrix_basis = basis
        scene.frame_set(current)
    if not_following:
        raise RigifyError(
            f"The deform bones of '{armature.name}' do not follow the FK controls "
            f"{', '.join(sorted(not_following))}: switch those limbs to FK (IK-FK at 1.0 in Rigify's "
            "panel) to fill them, or choose Spline Interpolation"
        )
    rotation_values = [np.array(values[joint]) if joint in values else None for joint in range(len(take.controls))]
    return rotation_values, np.array(locations)
