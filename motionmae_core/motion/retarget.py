"""Blender armature poses <-> the model skeleton's motion (numpy only, runs inside Blender).

Blender stores a pose bone's rotation Q_j relative to the bone's rest pose, in
the bone's own axes; its armature-space rest rotation is B_j and a posed
bone's armature-space rotation is M_j = M_parent B_parent^-1 B_j Q_j. The
model, like BVH, stores each joint's rotation E_j relative to its parent in
one fixed set of axes in which every joint's rest rotation is the identity.
Blender's BVH importer builds exactly such an armature: rest heads at the BVH
offsets, axes turned by a fixed rotation C (model axes -> armature axes), and
keys Q_j = A_j^-1 E_j A_j with A_j = C^-1 B_j. The joint's global rotation in
model axes is therefore G_j = C^-1 M_j B_j^-1 C, and G_parent^-1 G_j = A_j Q_j
A_j^-1 = E_j: each bone's conversion needs only its own rest rotation, and
forward kinematics on the converted rotations gives C^-1 times Blender's
posed heads, i.e. the BVH's global positions.

The root's position is its posed head C^-1 (h_root + B_root L) for the pose
location L, with the root's parent (if any) at rest. Euler and axis-angle
values use Blender's layout: Euler (x, y, z) angles whatever the order, mode
"XYZ" meaning X applied first (R = Rz Ry Rx), axis-angle (angle, x, y, z).

Rigs of other conventions (Mixamo, Rigify, CMU, custom) have another rest
pose, other bone lengths and other bone axes than the skeleton's joints, and
bones the skeleton does not have. :class:`Rig` holds an armature's rest pose
as arrays, :func:`align_rest_poses` finds the skeleton's pose that looks like
the rig's rest pose (global rotations R_j, the "reference pose"), and
:func:`rig_to_model` / :func:`model_to_rig` convert poses through it: with
g_b = A_b Q_b A_b^-1 a bone's pose in model axes (A_b = C^-1 W B_b, W the
armature object's rotation), a joint's global rotation is G_j = (product of g
from the top bone down to its bone) R_j, so its local rotation is
E_j = R_p^-1 g_k ... g_b R_j, with g_k ... the bones between the bone of its
parent joint and its own (twist segments, extra spine bones). E_j depends on
no other mapped bone, so a joint is known exactly where its bone is keyed.
The BVH case above is R = I with every bone a joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import bone_names, rotations
from .skeleton import Skeleton, forward_kinematics, forward_kinematics_quaternion, global_to_local_quaternions

# The BVH importer's default axis conversion (BVH forward -Z, up Y onto Blender's forward Y, up Z):
# its columns are the model's X, Y, Z axes in armature space.
ARMATURE_FROM_MODEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
BLENDER_EULER_MODES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def bone_axes_in_model(bone_rest_rotations: np.ndarray) -> np.ndarray:
    """Armature-space rest rotations B_j (J, 3, 3) -> A_j = C^-1 B_j as quaternions (J, 4)."""
    return rotations.matrix_to_quaternion(ARMATURE_FROM_MODEL.T @ np.asarray(bone_rest_rotations))


def pose_to_model_rotations(pose_quaternions: np.ndarray, bone_rest_rotations: np.ndarray) -> np.ndarray:
    """Pose-bone rotations (..., J, 4) -> the model's local rotations E_j = A_j Q_j A_j^-1 (..., J, 4)."""
    axes = bone_axes_in_model(bone_rest_rotations)
    pose = rotations.normalize_quaternion(pose_quaternions)
    return rotations.quaternion_multiply(rotations.quaternion_multiply(axes, pose), rotations.quaternion_invert(axes))


def model_to_pose_rotations(local_quaternions: np.ndarray, bone_rest_rotations: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_to_model_rotations`; conjugation keeps each quaternion's sign."""
    axes = bone_axes_in_model(bone_rest_rotations)
    inverse = rotations.quaternion_invert(axes)
    return rotations.quaternion_multiply(rotations.quaternion_multiply(inverse, local_quaternions), axes)


def pose_to_model_root_positions(root_locations: np.ndarray, root_rest_matrix: np.ndarray) -> np.ndarray:
    """The root bone's pose locations (T, 3) and armature-space rest matrix (4, 4) -> root positions (T, 3).

    The matrix may also be one per frame (T, 4, 4): the frame the location
    moves the bone in, when the bones above it are posed.
    """
    rest = np.asarray(root_rest_matrix)
    heads = rest[..., :3, 3] + np.einsum("...ij,...j->...i", rest[..., :3, :3], root_locations)
    return heads @ ARMATURE_FROM_MODEL  # C^-1 h for each row h


def model_to_pose_root_locations(root_positions: np.ndarray, root_rest_matrix: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_to_model_root_positions`."""
    rest = np.asarray(root_rest_matrix, dtype=np.float64)
    heads = np.asarray(root_positions) @ ARMATURE_FROM_MODEL.T
    # the exact inverse, not the transpose: Blender's single-precision rest rotation is orthonormal only to 1e-7
    return np.einsum("...ij,...j->...i", np.linalg.inv(rest[..., :3, :3]), heads - rest[..., :3, 3])


def skeleton_from_rest_heads(names, parents, rest_heads: np.ndarray) -> Skeleton:
    """A skeleton whose offsets are the armature's rest heads (J, 3) relative to each parent, in model axes."""
    parents = np.asarray(parents)
    heads = np.asarray(rest_heads, dtype=np.float64)
    offsets = heads - heads[np.maximum(parents, 0)]
    offsets[0] = heads[0]
    return Skeleton(names=tuple(names), parents=parents, offsets=offsets @ ARMATURE_FROM_MODEL)


def _check_euler_mode(mode: str) -> str:
    if mode not in BLENDER_EULER_MODES:
        raise ValueError(f"{mode!r} is not a Blender Euler rotation mode ({', '.join(BLENDER_EULER_MODES)})")
    return mode


def _core_order(mode: str) -> tuple[str, list[int]]:
    """Blender's mode "XYZ" is R = Rz Ry Rx: the core's intrinsic order "ZYX", angles (z, y, x)."""
    order = _check_euler_mode(mode)[::-1]
    return order, [_AXIS_INDEX[axis] for axis in order]


def blender_euler_to_quaternion(euler: np.ndarray, mode: str) -> np.ndarray:
    """Blender Euler values (..., 3) in rotation mode ``mode`` -> quaternions (..., 4)."""
    order, columns = _core_order(mode)
    return rotations.euler_angles_to_quaternion(np.asarray(euler)[..., columns], order)


def _nearest_turn(angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``angles`` shifted by whole turns to lie within half a turn of ``reference``."""
    return angles + 2.0 * np.pi * np.round((reference - angles) / (2.0 * np.pi))


def quaternion_to_blender_euler(
    quaternions: np.ndarray, mode: str, keyed_euler: np.ndarray, keyed: np.ndarray
) -> np.ndarray:
    """Quaternions (T, ..., 4) -> Blender Euler values (T, ..., 3), each frame compatible with the one before.

    Frames where ``keyed`` (T, ...) is True return ``keyed_euler`` (T, ..., 3)
    unchanged; every other frame takes whichever of the two Euler triples of
    its rotation, shifted by whole turns, lies closest to the previous frame's
    values, as Blender's ``to_euler(mode, compatible)`` does, so that the
    F-curves through them do not jump.
    """
    order, columns = _core_order(mode)
    angles = rotations.quaternion_to_euler_angles(quaternions, order)
    # the other solution of a Tait-Bryan triple: (a + pi, pi - b, c + pi)
    flipped = angles * np.array([1.0, -1.0, 1.0]) + np.pi
    first = np.empty_like(angles)
    second = np.empty_like(angles)
    first[..., columns] = angles
    second[..., columns] = flipped
    keyed = np.asarray(keyed, dtype=bool)
    result = np.where(keyed[..., None], keyed_euler, first)
    for frame in range(1, len(result)):
        previous = result[frame - 1]
        candidates = np.stack([_nearest_turn(first[frame], previous), _nearest_turn(second[frame], previous)])
        closest = np.abs(candidates - previous).sum(-1).argmin(0)
        chosen = np.take_along_axis(candidates, closest[None, ..., None], axis=0)[0]
        result[frame] = np.where(keyed[frame][..., None], result[frame], chosen)
    return result


def blender_axis_angle_to_quaternion(axis_angle: np.ndarray) -> np.ndarray:
    """Blender axis-angle values (..., 4) as (angle, x, y, z) -> quaternions (..., 4)."""
    values = np.asarray(axis_angle)
    axis = values[..., 1:]
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    # Blender poses a zero axis as no rotation
    unit_axis = np.where(length > 1e-12, axis / np.maximum(length, 1e-12), 0.0)
    return rotations.axis_angle_to_quaternion(unit_axis * values[..., :1])


def quaternion_to_blender_axis_angle(quaternions: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) -> Blender axis-angle (..., 4), angle in [0, 2 pi] so that
    quaternions continuous in sign give continuous values; no rotation is (0, 0, 1, 0)."""
    q = rotations.normalize_quaternion(quaternions)
    sine = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sine, q[..., :1])
    axis = np.where(sine > 1e-12, q[..., 1:] / np.maximum(sine, 1e-12), np.array([0.0, 1.0, 0.0]))
    return np.concatenate([angle, axis], axis=-1)


# Bandai-Namco-2's joints in a natural pose: per joint the mean local rotation over every frame of the
# dataset's 24 dataset-2_walk_normal_*.bvh clips (the root's with its facing turned onto +X), to 4 decimals.
# It carries the dataset's twist conventions (which way each joint's axes face about its bone), which the
# skeleton's offsets alone cannot tell: tests/motion/test_rigs.py recomputes it from the data.
BANDAI_NAMCO_2_NATURAL_POSE = {
    "Hips": (0.0308, -0.6961, -0.7167, -0.0300),
    "Spine": (0.7062, 0.7059, -0.0342, 0.0439),
    "Chest": (0.9990, -0.0004, 0.0137, 0.0427),
    "Neck": (0.9996, -0.0127, 0.0028, 0.0256),
    "Head": (0.9993, -0.0092, -0.0169, 0.0305),
    "Shoulder_L": (0.5827, -0.4184, -0.4064, -0.5659),
    "UpperArm_L": (0.7720, 0.1336, -0.2442, -0.5714),
    "LowerArm_L": (0.9766, 0.0553, -0.2075, 0.0064),
    "Hand_L": (0.9956, 0.0510, -0.0387, 0.0688),
    "Shoulder_R": (0.5983, 0.4400, -0.3967, 0.5395),
    "UpperArm_R": (0.7896, 0.1348, -0.2503, -0.5438),
    "LowerArm_R": (0.9836, 0.0859, -0.1580, 0.0101),
    "Hand_R": (0.9944, 0.0481, -0.0093, 0.0934),
    "UpperLeg_L": (0.0335, -0.0804, 0.0634, -0.9942),
    "LowerLeg_L": (0.9533, 0.0004, 0.3020, -0.0001),
    "Foot_L": (0.8693, -0.0035, -0.4935, 0.0286),
    "Toes_L": (0.9843, -0.0023, -0.1763, -0.0009),
    "UpperLeg_R": (0.1097, 0.9908, -0.0019, -0.0790),
    "LowerLeg_R": (0.9553, -0.0002, 0.2955, 0.0002),
    "Foot_R": (0.8750, 0.0166, -0.4819, 0.0438),
    "Toes_R": (0.9773, -0.0026, -0.2118, -0.0005),
}
NATURAL_POSES = (BANDAI_NAMCO_2_NATURAL_POSE,)


def natural_pose(skeleton: Skeleton) -> np.ndarray | None:
    """Local rotations (J, 4) of a natural pose of ``skeleton``, where one is known for its joints."""
    for pose in NATURAL_POSES:
        if set(pose) == set(skeleton.names):
            return rotations.normalize_quaternion(np.array([pose[name] for name in skeleton.names]))
    return None


@dataclass(frozen=True)
class Rig:
    """An armature's bones at rest as plain arrays, parents before children (what Blender's bones hold)."""

    names: tuple[str, ...]
    parents: np.ndarray  # (N,) each bone's parent, -1 for a bone without one
    rest_matrices: np.ndarray  # (N, 4, 4) armature-space rest matrices (Bone.matrix_local)
    tails: np.ndarray  # (N, 3) armature-space rest tails (Bone.tail_local)
    world_matrix: np.ndarray = field(default_factory=lambda: np.eye(4))  # the armature object's matrix_world

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=np.int64)
        rest = np.asarray(self.rest_matrices, dtype=np.float64)
        if rest.shape != (len(parents), 4, 4) or np.shape(self.tails) != (len(parents), 3):
            raise ValueError("rig names, parents, rest matrices and tails disagree in length")
        if np.any(parents >= np.arange(len(parents))):
            raise ValueError("rig bones must be ordered parents first")
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "rest_matrices", rest)
        object.__setattr__(self, "tails", np.asarray(self.tails, dtype=np.float64))
        object.__setattr__(self, "world_matrix", np.asarray(self.world_matrix, dtype=np.float64))

    def index(self, name: str) -> int:
        return self._indices[name]

    @cached_property
    def _indices(self) -> dict[str, int]:
        return {name: index for index, name in enumerate(self.names)}

    def ancestors(self, bone: int) -> list[int]:
        """The bones above ``bone``, top down."""
        above = []
        while self.parents[bone] >= 0:
            bone = self.parents[bone]
            above.append(bone)
        return above[::-1]

    @cached_property
    def world_rest_rotations(self) -> np.ndarray:
        """(N, 3, 3) the bones' rest rotations in world axes, without the object's scale (W B_b)."""
        u, _, vt = np.linalg.svd(self.world_matrix[:3, :3])
        world_rotation = u @ vt
        rest = rotations.quaternion_to_matrix(rotations.matrix_to_quaternion(self.rest_matrices[:, :3, :3]))
        return world_rotation @ rest

    def model_points(self, points: np.ndarray) -> np.ndarray:
        """Armature-space points (..., 3) -> world points in model axes (..., 3), in world units."""
        world = np.asarray(points) @ self.world_matrix[:3, :3].T + self.world_matrix[:3, 3]
        return world @ ARMATURE_FROM_MODEL

    def pose_frames(self, bone: int, quaternions: np.ndarray, locations: np.ndarray) -> np.ndarray:
        """(T, 4, 4) the world matrix that ``bone``'s pose location and rotation apply in: its rest matrix,
        moved by the poses (T, N, 4) rotations and (T, N, 3) locations of the bones above it."""
        path = [*self.ancestors(bone), bone]
        frame = np.broadcast_to(self.rest_matrices[path[0]], (len(quaternions), 4, 4))
        for above, below in zip(path, path[1:], strict=False):
            basis = np.zeros_like(frame)
            basis[:, :3, :3] = rotations.quaternion_to_matrix(rotations.normalize_quaternion(quaternions[:, above]))
            basis[:, :3, 3] = locations[:, above]
            basis[:, 3, 3] = 1.0
            frame = frame @ basis @ np.linalg.inv(self.rest_matrices[above]) @ self.rest_matrices[below]
        return self.world_matrix @ frame


@dataclass(frozen=True)
class Retarget:
    """Which bone of a rig drives which joint of a skeleton, and how their rest poses line up.

    ``reference_pose`` (J, 4) holds the skeleton's global rotations in the
    pose that looks like the rig's rest pose; ``scale`` is skeleton units per
    world unit, for the root's motion. Joints without a bone (-1) keep their
    local rotation in the reference pose.
    """

    rig: Rig
    skeleton: Skeleton
    joint_bones: np.ndarray  # (J,) the rig bone standing for each joint, -1 for none
    reference_pose: np.ndarray  # (J, 4)
    scale: float = 1.0
    # per joint, the bones whose poses come between its parent joint's bone and its own, top down
    # (for the root, the bones above its bone); empty for joints without a bone
    chains: tuple[tuple[int, ...], ...] = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "joint_bones", np.asarray(self.joint_bones, dtype=np.int64))
        object.__setattr__(self, "reference_pose", rotations.normalize_quaternion(np.asarray(self.reference_pose)))
        num_joints = self.skeleton.num_joints
        if self.joint_bones.shape != (num_joints,) or self.reference_pose.shape != (num_joints, 4):
            raise ValueError("a retarget needs one bone and one reference rotation per joint")
        if self.joint_bones[0] < 0:
            raise ValueError(f"no bone stands for the root joint {self.skeleton.names[0]}")
        bones = self.joint_bones[self.joint_bones >= 0]
        if len(set(bones.tolist())) != len(bones):
            raise ValueError("a bone stands for two joints")
        object.__setattr__(self, "chains", self._chains())

    def _chains(self) -> tuple[tuple[int, ...], ...]:
        names, bone_names = self.skeleton.names, self.rig.names
        chains = []
        for joint, bone in enumerate(self.joint_bones):
            if bone < 0:
                chains.append(())
                continue
            above = self.rig.ancestors(bone)
            ancestor = self.skeleton.parents[joint]
            while ancestor >= 0 and self.joint_bones[ancestor] < 0:
                ancestor = self.skeleton.parents[ancestor]
            if ancestor < 0:
                chains.append(tuple(above))
                continue
            ancestor_bone = self.joint_bones[ancestor]
            if ancestor_bone not in above:
                raise ValueError(
                    f"bone '{bone_names[bone]}' for joint {names[joint]} is not below bone "
                    f"'{bone_names[ancestor_bone]}' for joint {names[ancestor]}"
                )
            chains.append(tuple(above[above.index(ancestor_bone) + 1 :]))
        return tuple(chains)

    @property
    def mapped(self) -> np.ndarray:
        return self.joint_bones >= 0

    @cached_property
    def body(self) -> Skeleton:
        """The skeleton's joints with the rig's proportions, in skeleton units: a joint whose bone and whose
        parent joint's bone both exist lies from its parent as the bones' heads do at rest, in the parent's
        axes of the reference pose; the other joints keep the skeleton's offsets. Forward kinematics on it
        with :func:`rig_to_model`'s rotations puts the joints about where the rig's bones are."""
        heads = self.scale * self.rig.model_points(self.rig.rest_matrices[:, :3, 3])
        parents = self.skeleton.parents
        offsets = np.array(self.skeleton.offsets, dtype=np.float64)
        for joint in range(1, self.skeleton.num_joints):
            bone, parent_bone = self.joint_bones[joint], self.joint_bones[parents[joint]]
            if bone >= 0 and parent_bone >= 0:
                to_parent_axes = rotations.quaternion_invert(self.reference_pose[parents[joint]])
                offsets[joint] = rotations.quaternion_apply(to_parent_axes, heads[bone] - heads[parent_bone])
        return Skeleton(self.skeleton.names, parents, offsets)

    @cached_property
    def parent_reference_pose(self) -> np.ndarray:
        """(J, 4) each joint's parent's rotation in the reference pose (the identity for the root)."""
        parents = self.reference_pose[np.maximum(self.skeleton.parents, 0)].copy()
        parents[0] = [1.0, 0.0, 0.0, 0.0]
        return parents


def _product(*quaternions: np.ndarray) -> np.ndarray:
    result = quaternions[0]
    for quaternion in quaternions[1:]:
        result = rotations.quaternion_multiply(result, quaternion)
    return result


def _chain_rotations(retarget: Retarget, bone_quaternions: np.ndarray) -> np.ndarray:
    """(T, J, 4) per joint the product of its chain's bone poses in model axes, top down."""
    result = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (len(bone_quaternions), len(retarget.joint_bones), 1))
    for joint, chain in enumerate(retarget.chains):
        for bone in chain:
            pose = pose_to_model_rotations(bone_quaternions[:, bone], retarget.rig.world_rest_rotations[bone])
            result[:, joint] = rotations.quaternion_multiply(result[:, joint], pose)
    return result


def rig_to_model(
    retarget: Retarget, bone_quaternions: np.ndarray, bone_locations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A rig's pose, (T, N, 4) rotations and (T, N, 3) locations of its bones, -> the skeleton's root
    positions (T, 3) and local rotations (T, J, 4). Only mapped bones and their chains are read."""
    mapped = retarget.mapped
    bones = retarget.joint_bones[mapped]
    parents = rotations.quaternion_invert(retarget.parent_reference_pose)
    # joints without a bone: their local rotation in the reference pose
    local = np.broadcast_to(
        rotations.quaternion_multiply(parents, retarget.reference_pose),
        (len(bone_quaternions), *retarget.reference_pose.shape),
    ).copy()
    own = pose_to_model_rotations(bone_quaternions[:, bones], retarget.rig.world_rest_rotations[bones])
    chain = _chain_rotations(retarget, bone_quaternions)[:, mapped]
    local[:, mapped] = _product(parents[mapped], chain, own, retarget.reference_pose[mapped])  # R_p^-1 K g R_j
    root = retarget.joint_bones[0]
    frames = retarget.rig.pose_frames(root, bone_quaternions, bone_locations)
    root_positions = retarget.scale * pose_to_model_root_positions(bone_locations[:, root], frames)
    return root_positions, local


def model_to_rig(
    retarget: Retarget,
    root_positions: np.ndarray,
    local_quaternions: np.ndarray,
    bone_quaternions: np.ndarray,
    bone_locations: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`rig_to_model`: per joint the pose rotation (T, J, 4) its bone takes (the identity
    for joints without a bone) and the root bone's pose location (T, 3). ``bone_quaternions`` (T, N, 4)
    and ``bone_locations`` (T, N, 3) give the poses of the chains' bones, which stay as they are."""
    mapped = retarget.mapped
    bones = retarget.joint_bones[mapped]
    chain = _chain_rotations(retarget, bone_quaternions)[:, mapped]
    own = _product(
        rotations.quaternion_invert(chain),
        retarget.parent_reference_pose[mapped],
        local_quaternions[:, mapped],
        rotations.quaternion_invert(retarget.reference_pose[mapped]),
    )  # g = K^-1 R_p E R_j^-1
    pose = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), local_quaternions.shape[:-1] + (1,))
    pose[:, mapped] = model_to_pose_rotations(own, retarget.rig.world_rest_rotations[bones])
    root = retarget.joint_bones[0]
    frames = retarget.rig.pose_frames(root, bone_quaternions, bone_locations)
    return pose, model_to_pose_root_locations(np.asarray(root_positions) / retarget.scale, frames)


def deform_rig(rig: Rig, bones) -> Rig:
    """The deform bones (Rigify's ``DEF-``) named in ``bones`` and the deform bones above them, as a rig of
    their own in which each hangs from the deform bone it follows (:func:`.bone_names.deform_bones`): a
    generated Rigify rig hangs them from mechanism bones (``DEF-thigh.L`` from ``ORG-spine``), so its own
    hierarchy does not say which deform bone moves which."""
    deform, deform_parents = bone_names.deform_bones(rig.names, rig.parents)
    position = {bone: at for at, bone in enumerate(deform)}
    wanted = set()
    for name in bones:
        if rig.index(name) not in position:
            raise ValueError(f"bone '{name}' is not a deform bone")
        at = position[rig.index(name)]
        while at >= 0 and at not in wanted:
            wanted.add(at)
            at = deform_parents[at]

    def depth(at: int) -> int:
        return 0 if deform_parents[at] < 0 else 1 + depth(deform_parents[at])

    order = sorted(wanted, key=lambda at: (depth(at), at))  # parents first
    new_index = {at: index for index, at in enumerate(order)}
    indices = [deform[at] for at in order]
    return Rig(
        names=[rig.names[bone] for bone in indices],
        parents=[new_index[deform_parents[at]] if deform_parents[at] >= 0 else -1 for at in order],
        rest_matrices=rig.rest_matrices[indices],
        tails=rig.tails[indices],
        world_matrix=rig.world_matrix,
    )


def rigid_poses(matrices: np.ndarray) -> np.ndarray:
    """4x4 matrices with their rotation part's scale (a stretched bone's) taken out."""
    rigid = np.array(matrices, dtype=np.float64)
    axes = rigid[..., :3, :3] / np.linalg.norm(rigid[..., :3, :3], axis=-2, keepdims=True)
    rigid[..., :3, :3] = rotations.quaternion_to_matrix(rotations.matrix_to_quaternion(axes))
    return rigid


def _pose_parent_frames(rig: Rig, parent_poses: np.ndarray) -> np.ndarray:
    """(T, N, 4, 4) where each bone's basis applies: P_p B_p^-1 B_b below a parent posed P_p, B_b for a root."""
    parents = rig.parents
    frames = np.broadcast_to(rig.rest_matrices, parent_poses.shape).copy()
    child = parents >= 0
    rest = rig.rest_matrices
    frames[:, child] = parent_poses[:, child] @ np.linalg.inv(rest[parents[child]]) @ rest[child]
    return frames


def pose_to_basis(rig: Rig, pose_matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Armature-space pose matrices (T, N, 4, 4) of the rig's bones, as Blender evaluates them
    (``PoseBone.matrix``, constraints applied) -> the pose rotations (T, N, 4) and locations (T, N, 3) that
    put bones without constraints there (P_b = P_p B_p^-1 B_b [L_b Q_b]); a stretched bone's scale is left out."""
    poses = rigid_poses(pose_matrices)
    parent_poses = poses[:, np.maximum(rig.parents, 0)]
    basis = np.linalg.inv(_pose_parent_frames(rig, parent_poses)) @ poses
    return rotations.matrix_to_quaternion(basis[..., :3, :3]), basis[..., :3, 3]


def basis_to_pose(rig: Rig, quaternions: np.ndarray, locations: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_to_basis`: pose rotations (T, N, 4) and locations (T, N, 3) -> armature-space
    pose matrices (T, N, 4, 4), parents first."""
    basis = np.zeros((*np.shape(locations)[:2], 4, 4))
    basis[..., :3, :3] = rotations.quaternion_to_matrix(rotations.normalize_quaternion(np.asarray(quaternions)))
    basis[..., :3, 3] = locations
    basis[..., 3, 3] = 1.0
    poses = np.empty_like(basis)
    rest = rig.rest_matrices
    for bone, parent in enumerate(rig.parents):
        frame = rest[bone] if parent < 0 else poses[:, parent] @ np.linalg.inv(rest[parent]) @ rest[bone]
        poses[:, bone] = frame @ basis[:, bone]
    return poses


def align_rest_poses(rig: Rig, skeleton: Skeleton, joint_bones: np.ndarray) -> Retarget:
    """The retarget whose reference pose is the skeleton's pose that looks most like the rig's rest pose.

    Each joint with a bone is turned so that the directions from it to the
    next joints with bones (or, where it has none below, its bone's tail)
    point where the rig's bones do: the smallest turn for one direction, the
    best-fitting rotation for several (hips, chest), on top of its parent's
    turn. What no direction fixes, the twist about a bone, comes from the pose
    the turns start from: the skeleton's zero pose (right for an armature
    imported from the skeleton's own BVH) or, where :func:`natural_pose` knows
    one, its natural pose, whichever needs the smaller turns. Root motion is
    scaled by the ratio of hip heights above the lowest joint with a bone.
    """
    joint_bones = np.asarray(joint_bones, dtype=np.int64)
    heads = rig.model_points(rig.rest_matrices[:, :3, 3])
    tails = rig.model_points(rig.tails)
    starts = [np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (skeleton.num_joints, 1))]
    if natural_pose(skeleton) is not None:
        starts.append(natural_pose(skeleton))
    fits = [_fit_rest_pose(skeleton, joint_bones, heads, tails, start) for start in starts]
    reference = min(fits, key=lambda fit: fit[0])[1]

    mapped = joint_bones >= 0
    local = global_to_local_quaternions(reference, skeleton)
    positions = forward_kinematics_quaternion(local, np.zeros(3), skeleton)[1]
    model_height = positions[0, 1] - positions[mapped, 1].min()
    rig_height = heads[joint_bones[0], 1] - heads[joint_bones[mapped], 1].min()
    if model_height <= 0.0 or rig_height <= 0.0:
        raise ValueError(f"no joint with a bone lies below the root joint {skeleton.names[0]}, to tell the body's size")
    return Retarget(rig, skeleton, joint_bones, reference, scale=float(model_height / rig_height))


def _fit_rest_pose(skeleton, joint_bones, heads, tails, start_local) -> tuple[float, np.ndarray]:
    """(the turns' total angle in radians, the reference pose (J, 4)) from the start pose's local rotations."""
    start_global, start_positions = forward_kinematics(
        rotations.quaternion_to_matrix(start_local), np.zeros(3), skeleton
    )
    turns = np.empty((skeleton.num_joints, 3, 3))
    total_angle = 0.0
    for joint in range(skeleton.num_joints):
        parent = skeleton.parents[joint]
        base = turns[parent] if parent >= 0 else np.eye(3)
        directions = _rest_directions(skeleton, joint_bones, heads, tails, joint, start_global, start_positions)
        if directions is None:
            turns[joint] = base
        else:
            model, rig = directions
            turns[joint] = _rotation_onto(model @ base.T, rig) @ base
        if parent >= 0:
            total_angle += _angle(base.T @ turns[joint])
    return total_angle, rotations.matrix_to_quaternion(turns @ start_global)


def _rest_directions(skeleton, joint_bones, heads, tails, joint, start_global, start_positions):
    """(model directions (k, 3) in the start pose, rig directions (k, 3)) for ``joint``, or None."""
    bone = joint_bones[joint]
    if bone < 0:
        return None
    model, rig = [], []
    for child in skeleton.children(joint):
        below = _first_mapped(skeleton, joint_bones, child)
        if below is not None:
            model.append(start_positions[below] - start_positions[joint])
            rig.append(heads[joint_bones[below]] - heads[bone])
    if not model:
        # a bone at the end of what is mapped (a foot without toes): its tail against the skeleton's next offset
        offsets = [skeleton.offsets[child] for child in skeleton.children(joint)]
        offsets += [skeleton.end_sites[joint]] if joint in skeleton.end_sites else []
        offset = max(offsets, key=np.linalg.norm, default=np.zeros(3))
        if np.linalg.norm(offset) < 1e-9:
            return None
        model.append(start_global[joint] @ offset)
        rig.append(tails[bone] - heads[bone])
    model, rig = np.array(model), np.array(rig)
    lengths = np.linalg.norm(model, axis=-1) * np.linalg.norm(rig, axis=-1)
    keep = lengths > 1e-9
    if not keep.any():
        return None
    return _unit(model[keep]), _unit(rig[keep])


def _first_mapped(skeleton, joint_bones, joint):
    """``joint`` if it has a bone, else the first joint with one down its first branch that has any."""
    if joint_bones[joint] >= 0:
        return joint
    for child in skeleton.children(joint):
        below = _first_mapped(skeleton, joint_bones, child)
        if below is not None:
            return below
    return None


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def _angle(matrix: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(matrix) - 1.0) / 2.0, -1.0, 1.0)))


def _rotation_onto(model: np.ndarray, rig: np.ndarray) -> np.ndarray:
    """The rotation taking unit directions ``model`` (k, 3) closest onto ``rig`` (k, 3): the best fit
    (Kabsch) where they span a plane, else the smallest turn of the first onto the first."""
    covariance = rig.T @ model
    u, singular, vt = np.linalg.svd(covariance)
    if len(model) > 1 and singular[1] > 1e-3 * singular[0]:
        return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return _swing(model[0], rig[0])


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    axis = np.cross(a, b)
    sine, cosine = np.linalg.norm(axis), float(a @ b)
    if sine < 1e-9:
        if cosine > 0.0:
            return np.eye(3)
        # opposite: half a turn about any axis across a
        axis = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
        sine = 0.0
    angle = np.arctan2(sine, cosine)
    return rotations.axis_angle_to_matrix(axis / np.linalg.norm(axis) * angle)
