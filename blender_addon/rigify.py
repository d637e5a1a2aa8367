"""Rigs that Rigify generates: the fill reads their deform bones and keys the controls an animator keys.

A generated Rigify rig (its armature has Rigify's ``rig_id``) moves its
deform bones (``DEF-``) through constraints, from mechanism bones that follow
the controls the animator keys; the deform bones have no keys of their own.
So the take is read from Blender's evaluation: on every frame of it
(``scene.frame_set``) the deform bones' poses become the rotations and
locations that would put bones without constraints there
(:func:`retarget.pose_to_basis` on :func:`retarget.deform_rig`), a take like
any other rig's, keyed where any bone of the armature has a key. A limb bone
split in twist segments is read on its original (``ORG-upper_arm.L``), which
turns with its control twist and all, where the segments share the twist.

Writing goes the other way, on each frame to key, with Blender's own
evaluation (``view_layer.update``) in between carrying each change through
the rig's constraints, whatever they are. The FK controls of
:data:`FK_CONTROLS` are turned, each after those that carry it (found once
per fill by turning each a little), each by the turn that takes its deform
bone's rotation to the fill's, and ``torso`` is moved by what the hips'
deform bone is off; all of them in one evaluation, each set off by what the
controls before it will move it. A limb in IK (its
IK-FK switch at 0.0, Rigify's default) is keyed on its IK controls
(:data:`LIMBS`): the hand's or foot's control moved with what that bone is
off, then the limb's plane turned about the line from its root to its end
(by the pole where the limb uses one), then the toe's control turned. A limb
between IK and FK, or a deform bone that does not follow, is refused before
anything is keyed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion, Vector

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


@dataclass(frozen=True)
class Limb:
    """A limb as Rigify names its bones, without the side: the bone holding its switches, its deform bones
    from the root down, and its IK controls."""

    switch: str  # holds IK_FK (0.0: IK, 1.0: FK) and pole_vector
    bones: tuple[str, str, str]  # root, middle, end
    end_control: str  # where the end bone goes, and how it turns
    plane_control: str  # without a pole, turns the limb about the line from its root to its end
    pole_control: str  # with one, where the middle bone points
    tip: tuple[str, str] | None = None  # a bone past the end, and the IK control that turns it


LIMBS = (
    Limb("upper_arm_parent", ("upper_arm", "forearm", "hand"), "hand_ik", "upper_arm_ik", "upper_arm_ik_target"),
    Limb("thigh_parent", ("thigh", "shin", "foot"), "foot_ik", "thigh_ik", "thigh_ik_target", ("toe", "toe_ik")),
)
IK, FK = 0.0, 1.0  # the values of Rigify's IK-FK switch
# the angle (degrees) between an IK limb's root bone and the line from its root to its end from which its plane
# is set by where its middle is, not by its root bone's roll (:func:`_turn_plane`)
PLANE_BEND = 5.0
_SIDE = re.compile(r"(\.[LR])?$")
# the rounds over the controls stop once every bone is within this many degrees of the fill's rotation
FOLLOW_TOLERANCE = 0.5
# a bone still this far (degrees) from the fill's direction once its control is keyed does not follow it (rounds
# that stop where they gain no more can leave a bone just over FOLLOW_TOLERANCE: a Bandai-Namco walk in FK
# keyed every 20 frames, 0.5 degrees on one frame, was refused)
NOT_FOLLOWING = 2.0
# in an IK limb, its root and middle bones: the end goes exactly where the fill has it (a planted foot stays
# planted), but Rigify's IK chains may stretch (IK_Stretch, on by default) and Blender's solver then bends a
# limb a little more or less than the fill does, even with the chain's scale set against it (a Bandai-Namco
# walk on the generated rig, its ground truth and its fills at k = 5, 10 and 20: thighs and shins up to 2.8
# degrees off the fill's direction, upper arms and forearms up to 4.6)
IK_NOT_FOLLOWING = 10.0
# rounds over all the controls: one is exact where each bone follows its control alone; Rigify's lower spine,
# which hangs from the torso's pivot, passes a little of the pelvis' twist to the bone above it, and an IK
# limb's plane turns with its end
SWEEPS = 4
# radians a control is turned by to see what it carries
NUDGE = 0.1
TRANSFORM_CHANNELS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")


class RigifyError(Exception):
    """The rig's controls cannot key the fill; the message says why."""


def is_rigify_rig(armature) -> bool:
    """A rig Rigify generated, with its controls (a deform-only copy of one is keyed as any rig is)."""
    return armature.data.get("rig_id") is not None and ROOT_CONTROL in armature.pose.bones


def _base_and_side(bone: str) -> tuple[str, str]:
    """``DEF-thigh.L`` or ``ORG-thigh.L`` -> (``thigh``, ``.L``)."""
    base = bone.removeprefix("DEF-").removeprefix(ORIGINAL_PREFIX)
    side = _SIDE.search(base).group(0)
    return (base.removesuffix(side) if side else base), side


def control_name(bone: str) -> str | None:
    """The FK control that turns a deform bone or its original (``DEF-thigh.L``, ``ORG-thigh.L`` ->
    ``thigh_fk.L``), or None."""
    base, side = _base_and_side(bone)
    control = FK_CONTROLS.get(base)
    return control + side if control else None


@dataclass(frozen=True)
class IkLimb:
    """A limb of the rig in IK: its bones as the take reads them (root, middle, end; the tip's or None) and
    the controls that pose them."""

    bones: tuple[str, str, str]
    end_control: str
    plane_control: str  # the pole where the limb uses one, else the control that turns its plane
    uses_pole: bool
    chain_control: str  # the control that heads the IK chain (the plane's, without a pole): its scale is keyed
    tip_bone: str | None = None
    tip_control: str | None = None


@dataclass(frozen=True)
class ControlChannel:
    """A property of a control (a rotation in the control's mode, or ``location``) that the fill keys, and
    the joints whose keys it carries (it is keyed where any of them is)."""

    control: str
    property_name: str
    joints: tuple[int, ...]


@dataclass
class RigifyTake:
    """A Rigify rig's motion over a take, on its deform bones (the limbs' on their originals, ``ORG-``):
    their rig, their values on every frame (as the controls' curves pose them), per joint its bone (None
    without one), and the controls that key them: the FK controls (each with the bone it turns), the limbs
    in IK, and every channel keyed."""

    armature: object
    rig: retarget.Rig  # the bones read, each hanging from the one it follows
    quaternions: np.ndarray  # (T, N, 4) per frame, per bone
    locations: np.ndarray  # (T, N, 3)
    joint_bones: list[str | None]
    fk_controls: dict[str, str]  # control -> the bone it turns
    ik_limbs: list[IkLimb]
    channels: list[ControlChannel]

    def controls_of(self, joint: int) -> list[str]:
        """The controls that carry a joint's keys."""
        return sorted({channel.control for channel in self.channels if joint in channel.joints})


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


def limbs_in_ik(armature) -> dict[tuple[Limb, str], bool]:
    """Per limb and side (``.L``, ``.R``) that has a switch, whether it is in IK (with its pole, or not: the
    value); a limb whose switch is animated or between IK and FK is refused."""
    fcurves = keys.action_fcurves(armature)
    in_ik = {}
    for limb in LIMBS:
        for side in (".L", ".R"):
            switch = armature.pose.bones.get(limb.switch + side)
            if switch is None or "IK_FK" not in switch:
                continue
            path = switch.path_from_id('["IK_FK"]')
            if fcurves is not None and fcurves.find(path) is not None:
                raise RigifyError(
                    f"The IK-FK switch of '{armature.name}' on {switch.name} is animated: the fill keys a limb in "
                    "IK or in FK over the whole take; key the switch's value once, or choose Spline Interpolation"
                )
            value = float(switch["IK_FK"])
            if abs(value - IK) > 1e-6 and abs(value - FK) > 1e-6:
                raise RigifyError(
                    f"The limb of {switch.name} on '{armature.name}' is between IK and FK (IK-FK {value:.2f}): set "
                    "it to 0.0 (IK) or 1.0 (FK) in Rigify's panel to fill it, or choose Spline Interpolation"
                )
            if abs(value - IK) <= 1e-6:
                in_ik[limb, side] = bool(switch.get("pole_vector", False))
    return in_ik


def _ik_limbs(armature, joint_bones: list[str | None]) -> tuple[list[IkLimb], dict[int, IkLimb]]:
    """The rig's limbs in IK, and which of them each joint's bone belongs to."""
    joint_of = {_base_and_side(bone): joint for joint, bone in enumerate(joint_bones) if bone}
    limbs, of_joint = [], {}
    for (limb, side), uses_pole in limbs_in_ik(armature).items():
        joints = [joint_of.get((bone, side)) for bone in limb.bones]
        if all(joint is None for joint in joints):
            continue
        if None in joints:
            missing = ", ".join(
                f"DEF-{bone}{side}" for bone, joint in zip(limb.bones, joints, strict=True) if joint is None
            )
            raise RigifyError(
                f"The limb of {limb.switch}{side} on '{armature.name}' is in IK but {missing} maps to no joint of "
                "the model: map all of the limb's deform bones, or switch it to FK"
            )
        tip = joint_of.get((limb.tip[0], side)) if limb.tip else None
        ik_limb = IkLimb(
            tuple(joint_bones[joint] for joint in joints),
            limb.end_control + side,
            (limb.pole_control if uses_pole else limb.plane_control) + side,
            uses_pole,
            limb.plane_control + side,
            joint_bones[tip] if tip is not None else None,
            limb.tip[1] + side if tip is not None else None,
        )
        limbs.append(ik_limb)
        of_joint.update({joint: ik_limb for joint in joints})
        if tip is not None:
            of_joint[tip] = ik_limb
    return limbs, of_joint


def _channels(armature, joint_bones, fk_controls: dict[int, str], ik_limbs: list[IkLimb], ik_of_joint):
    """What the fill keys: each FK control's rotation, the torso's location, and each IK limb's controls."""
    pose_bones = armature.pose.bones

    def rotation(control: str) -> str:
        return keys.rotation_property(pose_bones[control])

    channels = [ControlChannel(ROOT_CONTROL, "location", (0,))]
    channels += [ControlChannel(control, rotation(control), (joint,)) for joint, control in fk_controls.items()]
    for limb in ik_limbs:
        joints = tuple(joint for joint, of in ik_of_joint.items() if of is limb and joint_bones[joint] in limb.bones)
        channels += [
            ControlChannel(limb.end_control, "location", joints),
            ControlChannel(limb.end_control, rotation(limb.end_control), joints),
            ControlChannel(limb.plane_control, "location" if limb.uses_pole else rotation(limb.plane_control), joints),
            ControlChannel(limb.chain_control, "scale", joints),
        ]
        if limb.tip_control:
            tip = next(joint for joint, of in ik_of_joint.items() if of is limb and joint_bones[joint] == limb.tip_bone)
            channels.append(ControlChannel(limb.tip_control, rotation(limb.tip_control), (tip,)))
    return channels


def read_take(armature, scene, joint_bones: list[str | None], frames: np.ndarray) -> RigifyTake:
    """The originals of the deform bones of ``joint_bones`` (per joint, a bone's name or None) and those above
    them on ``frames``, with the controls that key each joint's bone."""
    mapped = [bone for bone in joint_bones if bone]
    rig = armature_rig(armature)
    try:
        followed, standing = _followed_bones(rig, retarget.deform_rig(rig, mapped))
    except ValueError as error:
        raise RigifyError(f"Rigify rig '{armature.name}': {error}; map the model's joints to its DEF- bones") from None
    joint_bones = [standing[bone] if bone else None for bone in joint_bones]
    ik_limbs, ik_of_joint = _ik_limbs(armature, joint_bones)
    fk_controls = {
        joint: control_name(bone) for joint, bone in enumerate(joint_bones) if bone and joint not in ik_of_joint
    }
    missing = [joint_bones[joint] for joint, control in fk_controls.items() if control is None]
    controls = [*fk_controls.values()] + [
        name
        for limb in ik_limbs
        for name in (limb.end_control, limb.plane_control, limb.chain_control, limb.tip_control)
        if name
    ]
    missing += [control for control in controls if control and control not in armature.pose.bones]
    if missing:
        raise RigifyError(f"Rigify rig '{armature.name}' has no control for {', '.join(missing)}")
    quaternions, locations = retarget.pose_to_basis(followed, evaluated_poses(armature, scene, followed.names, frames))
    return RigifyTake(
        armature,
        followed,
        quaternions,
        locations,
        list(joint_bones),
        {control: joint_bones[joint] for joint, control in fk_controls.items()},
        ik_limbs,
        _channels(armature, joint_bones, fk_controls, ik_limbs, ik_of_joint),
    )


def _carried(armature, controls: list[str], bones: list[str]) -> dict[str, set[str]]:
    """Per control, those of ``controls`` and ``bones`` that move with it as one piece, found by turning it a
    little and letting Blender evaluate the rig: whatever parents and constraints carry them (Rigify's lower
    spine hangs from the torso's pivot, not from the spine above it)."""
    update = bpy.context.view_layer.update
    pose_bones = armature.pose.bones
    names = list(dict.fromkeys([*controls, *bones]))
    update()  # the poses as the rig stands now, whatever was changed last
    before = {name: np.array(pose_bones[name].matrix) for name in names}
    carried = {}
    turn = np.array(Matrix.Rotation(NUDGE, 3, Vector((1.0, 1.0, 1.0)).normalized()))
    for control in controls:
        channels = {name: tuple(getattr(pose_bones[control], name)) for name in TRANSFORM_CHANNELS}
        nudge = _about(before[control][:3, 3], turn)
        pose_bones[control].matrix = Matrix((nudge @ before[control]).tolist())
        update()
        after = {name: np.array(pose_bones[name].matrix) for name in names}
        carried[control] = {
            name
            for name in names
            if np.abs(after[name] - nudge @ before[name]).max() < np.abs(after[name] - before[name]).max()
        }
        for name, value in channels.items():  # exactly as they were (a basis matrix would round them)
            setattr(pose_bones[control], name, value)
    update()
    return carried


def _order(controls: list[str], carried: dict[str, set[str]]) -> list[str]:
    """The controls, each after those that carry it."""
    return sorted(controls, key=lambda name: sum(name in carried[other] for other in controls if other != name))


def _about(point: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """The armature-space transform (4, 4) that turns by ``turn`` (3, 3) about ``point``."""
    transform = np.eye(4)
    transform[:3, :3] = turn
    transform[:3, 3] = point - turn @ point
    return transform


def _rotation(matrix) -> np.ndarray:
    axes = np.array(matrix)[:3, :3]
    return axes / np.linalg.norm(axes, axis=0)


def _pose(pose_bone, matrix: np.ndarray) -> None:
    """Sets a control's armature-space pose, its locked channels kept as they were (as Blender's own tools
    keep them: Rigify locks what a control is not for, such as all but the twist of an IK limb's plane)."""
    locked_location = [axis for axis in range(3) if pose_bone.lock_location[axis]]
    locked_euler = (
        [axis for axis in range(3) if pose_bone.lock_rotation[axis]] if len(pose_bone.rotation_mode) == 3 else []
    )
    location, euler = tuple(pose_bone.location), tuple(pose_bone.rotation_euler)
    pose_bone.matrix = Matrix(matrix.tolist())
    for axis in locked_location:
        pose_bone.location[axis] = location[axis]
    for axis in locked_euler:
        pose_bone.rotation_euler[axis] = euler[axis]


def _turned(control_pose: np.ndarray, bone_pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``control_pose`` (armature space) turned about its head by what ``bone_pose``'s rotation is off ``target``'s."""
    wanted = control_pose.copy()
    wanted[:3, :3] = target[:3, :3] @ _rotation(bone_pose).T @ control_pose[:3, :3]
    return wanted


def _pose_turn(pose_bone, matrix: np.ndarray) -> None:
    """:func:`_pose` for a turn alone: the control's location and scale stay exactly as they were (the set
    matrix's rounding would otherwise creep into them, frame after frame of a solve)."""
    location, scale = tuple(pose_bone.location), tuple(pose_bone.scale)
    _pose(pose_bone, matrix)
    pose_bone.location, pose_bone.scale = location, scale


def _turn(armature, control: str, bone: str, target: np.ndarray) -> None:
    """Turns ``control`` (in armature space, about its head) by what the bone it turns is off ``target``."""
    pose_bones = armature.pose.bones
    _pose_turn(
        pose_bones[control], _turned(np.array(pose_bones[control].matrix), np.array(pose_bones[bone].matrix), target)
    )


def _move_with(armature, control: str, bone: str, target: np.ndarray) -> None:
    """Moves and turns ``control`` (in armature space) with what the bone it carries is off ``target``."""
    pose_bones = armature.pose.bones
    off = retarget.rigid_poses(target) @ np.linalg.inv(retarget.rigid_poses(np.array(pose_bones[bone].matrix)))
    _pose(pose_bones[control], off @ np.array(pose_bones[control].matrix))


def _angle_about(axis: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    """The angle (radians, right-handed about ``axis``) from ``start`` to ``end`` seen along ``axis``; 0 where
    either lies on it."""
    start, end = start - (start @ axis) * axis, end - (end @ axis) * axis
    if min(np.linalg.norm(start), np.linalg.norm(end)) < 1e-9:
        return 0.0
    return float(np.arctan2(axis @ np.cross(start, end), start @ end))


def _turn_plane(armature, limb: IkLimb, targets: dict) -> None:
    """Turns the limb about the line from its root to its end by what it is off the fill about that line: its
    pole moved about that line, or without one its plane control twisted about its own length (in its basis:
    the control heads the IK chain, so its evaluated pose holds the chain's stretch). A bent limb turns so that
    its middle bone is where the fill has it; a limb all but straight, whose middle says nothing of that turn,
    so that its root bone's roll is the fill's (in proportion between, up to a bend of PLANE_BEND degrees)."""
    pose_bones = armature.pose.bones
    root, middle, end = (np.array(pose_bones[bone].head) for bone in limb.bones)
    axis = end - root
    if np.linalg.norm(axis) < 1e-9:
        return
    axis = axis / np.linalg.norm(axis)
    root_target = targets[limb.bones[0]]
    wanted = targets[limb.bones[1]][:3, 3] - root_target[:3, 3]
    off_the_line = np.linalg.norm(wanted - (wanted @ axis) * axis) / max(np.linalg.norm(wanted), 1e-12)
    bent = min(1.0, off_the_line / np.sin(np.radians(PLANE_BEND)))
    roll = _angle_about(axis, _rotation(pose_bones[limb.bones[0]].matrix)[:, 0], _rotation(root_target)[:, 0])
    angle = bent * _angle_about(axis, middle - root, wanted) + (1.0 - bent) * roll
    control = pose_bones[limb.plane_control]
    if limb.uses_pole:
        matrix = np.array(control.matrix)
        matrix[:3, 3] = root + np.array(Matrix.Rotation(angle, 3, axis.tolist())) @ (matrix[:3, 3] - root)
        _pose(control, matrix)
        return
    length = _rotation(control.matrix)[:, 1]
    twist = Quaternion((0.0, 1.0, 0.0), angle * float(np.sign(length @ axis)))
    if control.rotation_mode == "QUATERNION":
        control.rotation_quaternion = control.rotation_quaternion @ twist
    elif control.rotation_mode != "AXIS_ANGLE":
        euler = control.rotation_euler
        control.rotation_euler = (euler.to_quaternion() @ twist).to_euler(control.rotation_mode, euler)


def _bend_as_the_fill(armature, limb: IkLimb, targets: dict) -> None:
    """Scales the control that heads an IK chain so that the limb, its end where the fill has it, bends as much
    as the fill's: Blender's solver, free to stretch the chain (Rigify's IK_Stretch), squashes a bent limb a
    little instead of bending it all the way, and Rigify's own IK snap corrects that by this scale too. Bones
    of lengths a and b at a bend (between their directions) of angle t reach sqrt(a^2 + b^2 + 2ab cos t)."""
    pose_bones = armature.pose.bones

    def reach(root, middle, end) -> float:
        upper, lower = middle - root, end - middle
        a, b = np.linalg.norm(upper), np.linalg.norm(lower)
        cosine = upper @ lower / max(a * b, 1e-12)
        return rest_a**2 + rest_b**2 + 2.0 * rest_a * rest_b * cosine

    wanted = [targets[bone][:3, 3] for bone in limb.bones]
    rest_a, rest_b = np.linalg.norm(wanted[1] - wanted[0]), np.linalg.norm(wanted[2] - wanted[1])
    now = reach(*(np.array(pose_bones[bone].head) for bone in limb.bones))
    control = pose_bones[limb.chain_control]
    control.scale = np.array(control.scale) * np.sqrt(max(now, 1e-12) / max(reach(*wanted), 1e-12))


def _move_root(armature, offset: np.ndarray) -> None:
    pose_bones = armature.pose.bones
    matrix = np.array(pose_bones[ROOT_CONTROL].matrix)
    matrix[:3, 3] += offset
    pose_bones[ROOT_CONTROL].matrix = Matrix(matrix.tolist())


def _degrees_off(pose_bone, target: np.ndarray, twist: bool = True) -> float:
    """Degrees between the bone's evaluated rotation and the target pose's, or with ``twist=False`` between
    their directions alone (Rigify's spine shares a twist between neighbouring bones: one may be out of
    reach where the direction is not)."""
    reached, wanted = _rotation(pose_bone.matrix), target[:3, :3] / np.linalg.norm(target[:3, :3], axis=0)
    cosine = (np.trace(reached.T @ wanted) - 1.0) / 2.0 if twist else reached[:, 1] @ wanted[:, 1]
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def _channel_value(pose_bone, property_name: str, reference) -> tuple[float, ...]:
    """The control's basis value of ``property_name``; a rotation on the side of ``reference`` (a value it
    had) so that the curves through old and new keys stay continuous."""
    if property_name in ("location", "scale"):
        return tuple(getattr(pose_bone, property_name))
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


def _sweep(armature, take: RigifyTake, order: list[str], carried: dict[str, set[str]], target: dict) -> None:
    """One round over the controls: the FK ones in ``order`` (the torso carrying the hips back after them),
    then the IK limbs' ends, then their bends, planes and tips; ``carried``: per FK control, what moves with it."""
    update = bpy.context.view_layer.update
    pose_bones = armature.pose.bones
    root_bone = take.joint_bones[0]
    # All FK controls in one evaluation (each evaluation of a Rigify rig takes longer than a frame change): a
    # control set before those above it have moved is set off by what they will move it, ``moved``, so that
    # it lands where wanted once they have.
    moved = {}

    def pose_now(name: str) -> np.ndarray:
        return moved.get(name, np.eye(4)) @ np.array(pose_bones[name].matrix)

    for control in order:
        pose_bone, carrier_moves = pose_bones[control], moved.get(control, np.eye(4))
        bone, control_pose = take.fk_controls[control], pose_now(control)
        wanted = _turned(control_pose, pose_now(bone), target[bone])
        basis_before = np.array(pose_bone.matrix_basis)
        _pose_turn(pose_bone, np.linalg.inv(carrier_moves) @ wanted)
        # what the control moves by, its locked channels kept, from its basis (its pose updates when evaluated)
        change = control_pose @ np.linalg.inv(basis_before) @ np.array(pose_bone.matrix_basis)
        change = change @ np.linalg.inv(control_pose)
        for name in carried[control]:
            moved[name] = change @ moved.get(name, np.eye(4))
    # the turns may have moved the hips; the torso carries them back
    _move_root(armature, target[root_bone][:3, 3] - pose_now(root_bone)[:3, 3])
    update()
    if not take.ik_limbs:
        return
    for limb in take.ik_limbs:
        # the end where the fill has it from the limb's root, wherever the rig's mechanism puts that root (Rigify's
        # spine, which stretches between its tweaks, carries the shoulders a little off the fill's), as in FK
        end = target[limb.bones[2]].copy()
        end[:3, 3] += np.array(pose_bones[limb.bones[0]].head) - target[limb.bones[0]][:3, 3]
        _move_with(armature, limb.end_control, limb.bones[2], end)
    update()
    # one evaluation for the rest: turning a limb about the line from its root to its end keeps the distances
    # its bend is measured by, and the tip turns with the end control alone
    for limb in take.ik_limbs:
        _bend_as_the_fill(armature, limb, target)
        _turn_plane(armature, limb, target)
        if limb.tip_control:
            _turn(armature, limb.tip_control, limb.tip_bone, target[limb.tip_bone])
    update()


def solve_controls(scene, take: RigifyTake, frames, targets: np.ndarray, progress=None) -> list[np.ndarray]:
    """Poses the controls on each of ``frames`` so that the bones they move reach ``targets`` (F, N, 4, 4),
    armature-space poses of ``take.rig``'s bones; returns per channel of ``take.channels`` its values (F, C)
    and leaves the rig as it was; ``progress`` is told the share of the frames done."""
    armature, rig = take.armature, take.rig
    pose_bones = armature.pose.bones
    checked = [bone for bone in take.joint_bones if bone]
    # the control to name for a bone that does not follow, and how far off it may be
    named = {bone: control for control, bone in take.fk_controls.items()}
    tolerance = dict.fromkeys(checked, NOT_FOLLOWING)
    for limb in take.ik_limbs:
        named.update({bone: limb.end_control for bone in (*limb.bones, limb.tip_bone) if bone})
        tolerance.update(dict.fromkeys(limb.bones[:2], IK_NOT_FOLLOWING))
    channels = take.channels
    saved = {name: pose_bones[name].matrix_basis.copy() for name in {channel.control for channel in channels}}
    values = [[] for _ in channels]
    not_following = {}  # control -> the most degrees a bone it moves was off
    current = scene.frame_current
    try:
        fk_controls = list(take.fk_controls)
        carried = _carried(armature, fk_controls, [*take.fk_controls.values(), take.joint_bones[0]])
        order = _order(fk_controls, carried)
        for row, frame in enumerate(frames):
            scene.frame_set(int(frame))
            # each channel's value before the changes (its curve's there): new values take its side, for continuity
            before = [tuple(getattr(pose_bones[channel.control], channel.property_name)) for channel in channels]
            target = dict(zip(rig.names, targets[row], strict=True))
            previous = np.full(len(checked), np.inf)
            for _ in range(SWEEPS):
                _sweep(armature, take, order, carried, target)
                errors = np.array([_degrees_off(pose_bones[bone], target[bone]) for bone in checked])
                if errors.max() < FOLLOW_TOLERANCE or np.abs(errors - previous).max() < FOLLOW_TOLERANCE / 5:
                    break  # there, or as near as the rig goes
                previous = errors
            for bone in checked:
                off = _degrees_off(pose_bones[bone], target[bone], twist=False)
                if off > tolerance[bone]:
                    not_following[named[bone]] = max(off, not_following.get(named[bone], 0.0))
            for number, channel in enumerate(channels):
                control = pose_bones[channel.control]
                values[number].append(_channel_value(control, channel.property_name, before[number]))
                # the same value, on the side just chosen: the next frame's changes start from it
                setattr(control, channel.property_name, values[number][-1])
            if progress is not None:
                progress((row + 1) / len(frames))
    finally:
        for name, basis in saved.items():
            pose_bones[name].matrix_basis = basis
        scene.frame_set(current)
    if not_following:
        raise RigifyError(
            f"The deform bones of '{armature.name}' do not follow the controls "
            + ", ".join(f"{control} (up to {off:.1f} degrees off)" for control, off in sorted(not_following.items()))
            + " (a constraint, a limit or a switch of the rig holds them elsewhere): fill them with Spline "
            "Interpolation, or free them"
        )
    return [np.array(channel_values) for channel_values in values]
