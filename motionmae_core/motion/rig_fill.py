"""The add-on's one call into the core: an armature's take, as Blender values, filled, as Blender values.

The add-on reads an armature's keys into a :class:`RigTake` (each bone's
rotation in its own rotation mode, on every frame of the take, as its
F-curves give it) and keys what :func:`fill_rig` returns. In between, all of
it plain numpy: the values to quaternions, the rig's pose onto the model's
skeleton (:mod:`.retarget`), the engine, and back into each bone's rotation
mode, with curves that stay continuous through the keys.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import engine, fcurves, masks, retarget, rotations
from .skeleton import Motion

QUATERNION, AXIS_ANGLE = "QUATERNION", "AXIS_ANGLE"


@dataclass(frozen=True)
class BoneRotation:
    """A bone's rotation property over the take's frames: ``values`` (T, C) in Blender's rotation ``mode``
    (QUATERNION: w, x, y, z; AXIS_ANGLE: angle, x, y, z; an Euler order such as XYZ: x, y, z)."""

    mode: str
    values: np.ndarray

    def quaternions(self) -> np.ndarray:
        if self.mode == QUATERNION:
            return np.asarray(self.values, dtype=np.float64)
        if self.mode == AXIS_ANGLE:
            return retarget.blender_axis_angle_to_quaternion(self.values)
        return retarget.blender_euler_to_quaternion(self.values, self.mode)


@dataclass
class RigTake:
    """An armature's take on the model's joints, frame t of every array being the take's t-th frame."""

    mapping: retarget.Retarget  # which bones drive which joints, and how their rest poses line up
    keyed: np.ndarray  # (T, J) a key on the joint's bone (the root's: on its rotation or its location)
    animated: np.ndarray  # (J,) the joint's bone has keys at all
    rotations: list[BoneRotation | None]  # per joint, its bone's rotation (None for a joint without a bone)
    root_locations: np.ndarray  # (T, 3) the root bone's location
    # the bones between mapped ones, which the fill leaves as they are: rig bone -> (rotation, location (T, 3))
    chain_poses: dict[int, tuple[BoneRotation, np.ndarray]] = field(default_factory=dict)
    frame_time: float = 1 / 30
    name: str = ""
    # a bone above the root's (of chain_poses) whose location carries the root's travel, where the root bone's
    # own location is not animated (an iClone rig's RL_BoneRoot, a game rig's root-motion bone); the fill
    # moves it, not the root bone, and its location keys are the root's. -1: none, the root bone moves itself.
    travel_bone: int = -1

    @property
    def known(self) -> np.ndarray:
        return masks.known_frames(self.keyed, self.animated)


class NothingToWrite(ValueError):
    """The request leaves no frame to key; the message says why."""


@dataclass(frozen=True)
class RigFill:
    """What to key: per joint its bone's rotation values (T, C) in the bone's mode (None without a bone),
    the locations (T, 3) of the bone that carries the root's travel (the take's travel bone, else the root
    bone), and the filled motion on the model's skeleton; for an operation, the frames (T, J) that get keys
    and how many gaps they are in."""

    rotations: list[np.ndarray | None]
    root_locations: np.ndarray
    motion: Motion
    write: np.ndarray | None = None
    gaps: int = 0
    # the model's fill leant all the way back to the take's own curves (on held-out keys it did no better, or
    # changed next to nothing)
    kept_curves: bool = False


def fill_gaps(take: RigTake, method, in_scope, writable_joints, key_step: int = 1, progress=None) -> RigFill:
    """Fill Gaps: every gap between a joint's keys within ``in_scope`` (T,) frames, on ``writable_joints``
    (J,), keyed every ``key_step``-th frame after a key; between the keys the fill leans towards the
    take's own curves where the model does worse on held-out keys."""
    gaps, write = masks.gap_frames_to_write(take.keyed, in_scope, writable_joints, key_step)
    if not gaps.any():
        raise NothingToWrite("every frame is keyed")
    filled = fill_rig(take, method, lean_on_curves=True, progress=progress)
    return replace(filled, write=write, gaps=masks.count_runs(gaps.any(axis=1)))


def predict_continuation(
    take: RigTake, method, num_frames: int, writable_joints, key_step: int = 1, progress=None
) -> RigFill:
    """Predict Continuation: the take's last ``num_frames`` frames (after its last key) on
    ``writable_joints`` (J,), keyed every ``key_step``-th frame."""
    write = masks.continuation_frames_to_write(len(take.keyed), num_frames, writable_joints, key_step)
    if not write.any():
        raise NothingToWrite("no keyed bones to continue")
    return replace(fill_rig(take, method, lean_on_curves=False, progress=progress), write=write, gaps=1)


@dataclass(frozen=True)
class RigCurves:
    """A take's F-curves on the model's skeleton (:class:`.engine.Curves`): as read on every frame, and
    through fewer keys as Blender would draw them, channel by channel in each bone's rotation mode, with
    the default keys' auto-clamped handles (:mod:`.fcurves`)."""

    take: RigTake
    motion: Motion

    def through(self, frames: slice, known: np.ndarray) -> Motion:
        take = self.take
        keyed = take.keyed[frames] & known

        def thinned(values: np.ndarray, keys: np.ndarray) -> np.ndarray:
            return fcurves.bezier_through_keys(values, keys) if keys.any() else values

        part = replace(
            take,
            keyed=keyed,
            rotations=[
                None if rotation is None else BoneRotation(rotation.mode, thinned(rotation.values[frames], keys))
                for rotation, keys in zip(take.rotations, keyed.T, strict=True)
            ],
            root_locations=thinned(take.root_locations[frames], keyed[:, 0]),
            chain_poses={
                bone: (
                    BoneRotation(rotation.mode, rotation.values[frames]),
                    thinned(location[frames], keyed[:, 0]) if bone == take.travel_bone else location[frames],
                )
                for bone, (rotation, location) in take.chain_poses.items()
            },
        )
        return _motions(part, _bone_poses(part)[1:])[0]  # the curves' poses alone


def model_motion(take: RigTake) -> tuple[Motion, RigCurves]:
    """The take on the model's skeleton: (what the engine fills, its known values from the keys; what the
    F-curves give, the curves an animator already has)."""
    motion, curves = _motions(take, _bone_poses(take))
    return motion, RigCurves(take, curves)


def _motions(take: RigTake, bone_poses) -> tuple[Motion, Motion]:
    skeleton = take.mapping.body  # the model's joints with the rig's proportions: what the animator sees
    return tuple(
        Motion(skeleton, *retarget.rig_to_model(take.mapping, *poses), take.frame_time, name=take.name)
        for poses in bone_poses
    )


def fill_rig(
    take: RigTake,
    method,
    lean_on_curves: bool = True,
    progress: Callable[[float], None] | None = None,
) -> RigFill:
    """Fills the take where it is not known with ``method`` (a model or a baseline's name); with
    ``lean_on_curves``, where the model does worse on held-out keys the fill leans towards the take's
    own curves (:func:`.engine.fill_motion`). ``progress`` is told the share of the model's windows done."""
    bone_poses = _bone_poses(take)
    motion, curves = _motions(take, bone_poses)
    known = take.known
    filled = engine.fill_motion(
        motion,
        known,
        method,
        RigCurves(take, curves) if lean_on_curves else None,
        _counter(progress, motion, known, method),
    )
    kept_curves = lean_on_curves and not isinstance(method, str) and _same_motion(filled, curves, ~known)
    pose_quaternions, root_locations = retarget.model_to_rig(
        take.mapping, filled.root_positions, filled.local_quaternions, *bone_poses[0]
    )
    if take.travel_bone >= 0:
        root_locations = _travel_locations(take, root_locations, *bone_poses[1])
    values: list[np.ndarray | None] = [None] * len(take.rotations)
    euler_joints: dict[str, list[int]] = {}
    for joint, rotation in enumerate(take.rotations):
        if rotation is None:
            continue
        if rotation.mode in retarget.BLENDER_EULER_MODES:
            euler_joints.setdefault(rotation.mode, []).append(joint)
            continue
        quaternions = rotations.remove_quaternion_sign_flips(pose_quaternions[:, joint], keep=take.keyed[:, joint])
        values[joint] = (
            quaternions if rotation.mode == QUATERNION else retarget.quaternion_to_blender_axis_angle(quaternions)
        )
    for mode, joints in euler_joints.items():
        # each Euler key must be compatible with the key before it, keyed or new, to keep the curves smooth
        keyed_values = np.stack([take.rotations[joint].values for joint in joints], axis=1)
        euler = retarget.quaternion_to_blender_euler(
            pose_quaternions[:, joints], mode, keyed_values, take.keyed[:, joints]
        )
        for column, joint in enumerate(joints):
            values[joint] = euler[:, column]
    return RigFill(values, root_locations, filled, kept_curves=kept_curves)


def _travel_locations(take: RigTake, root_locations: np.ndarray, bone_quaternions, bone_locations) -> np.ndarray:
    """(T, 3) the travel bone's locations that put the root bone's head where ``root_locations`` (T, 3), as
    the root bone's own, would, the root bone keeping its location (``bone_quaternions`` (T, N, 4) and
    ``bone_locations`` (T, N, 3): the rig's poses as the curves give them). The head moves with the travel
    bone's location as the frame that location applies in moves it (linearly: the bones between keep their
    poses), so the change the root bone's own location would make is carried over to it."""
    rig, root = take.mapping.rig, take.mapping.joint_bones[0]
    root_frames = rig.pose_frames(root, bone_quaternions, bone_locations)[:, :3, :3]
    travel_frames = rig.pose_frames(take.travel_bone, bone_quaternions, bone_locations)[:, :3, :3]
    head_moves = np.einsum("tij,tj->ti", root_frames, root_locations - take.root_locations)
    return bone_locations[:, take.travel_bone] + np.linalg.solve(travel_frames, head_moves[..., None])[..., 0]


def _same_motion(a: Motion, b: Motion, where: np.ndarray) -> bool:
    """Whether two motions agree where ``where`` (T, J) is True (rotations up to their sign)."""
    alignment = np.abs((a.local_quaternions * b.local_quaternions).sum(-1))[where]
    roots = np.linalg.norm(a.root_positions - b.root_positions, axis=-1)[where[:, 0]]
    return bool(np.all(alignment > 1.0 - 1e-9) and np.all(roots <= 1e-9 * (1.0 + np.abs(b.root_positions).max())))


def _bone_poses(take: RigTake):
    """The rig's bone rotations (T, N, 4) and locations (T, N, 3), twice: as the keys give them (the mapped
    bones' on their known frames, the identity elsewhere) and as the F-curves give them on every frame; the
    chains' on every frame in both. Each bone's values are turned into quaternions once."""
    mapping = take.mapping
    num_frames, root = len(take.keyed), mapping.joint_bones[0]
    curve_quaternions = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (num_frames, len(mapping.rig.names), 1))
    curve_locations = np.zeros((num_frames, len(mapping.rig.names), 3))
    for joint, rotation in enumerate(take.rotations):
        if rotation is not None:
            curve_quaternions[:, mapping.joint_bones[joint]] = rotation.quaternions()
    curve_locations[:, root] = take.root_locations
    for bone, (rotation, location) in take.chain_poses.items():
        curve_quaternions[:, bone] = rotation.quaternions()
        curve_locations[:, bone] = location
    quaternions, locations = curve_quaternions.copy(), curve_locations.copy()
    unknown = ~take.known
    for joint, rotation in enumerate(take.rotations):
        if rotation is not None:
            quaternions[unknown[:, joint], mapping.joint_bones[joint]] = [1.0, 0.0, 0.0, 0.0]
    locations[unknown[:, 0], root] = 0.0
    return (quaternions, locations), (curve_quaternions, curve_locations)


def _counter(progress, motion: Motion, known: np.ndarray, method):
    """The engine's per-batch window counts as a share of all the windows it will fill, for ``progress``."""
    windows = engine.windows_to_fill(motion, known, method) if progress is not None else 0
    if not windows:
        return None
    done = 0

    def count(filled_windows: int) -> None:
        nonlocal done
        done += filled_windows
        progress(done / windows)

    return count
