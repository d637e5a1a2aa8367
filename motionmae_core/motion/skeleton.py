"""Skeletons, motion clips and forward/inverse kinematics in numpy.

A skeleton lists joints in an order where every parent comes before its
children; joint 0 is the root. Offsets are the constant translations of each
joint in its parent's frame (the root's offset is unused: the root's global
position is part of the motion). :mod:`motionmae_core.model.kinematics_torch`
holds the same kinematics in torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import bone_names, rotations


@dataclass(frozen=True)
class Skeleton:
    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int, parents[0] == -1
    offsets: np.ndarray  # (J, 3)
    # BVH End Site offsets by joint index; kept so that written files match the input
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if parents.ndim != 1 or offsets.shape != (len(parents), 3) or len(self.names) != len(parents):
            raise ValueError("skeleton names, parents and offsets disagree in length")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, len(parents))):
            raise ValueError("skeleton joints must be ordered parents first, with joint 0 the only root")
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def children(self, joint: int) -> list[int]:
        return [j for j, p in enumerate(self.parents) if p == joint]

    def side_partners(self) -> np.ndarray | None:
        """(J,) each joint's counterpart on the other side (itself on the midline), by name; None where a
        side has no counterpart, the hierarchy is not symmetric, or no joint has a side."""
        split = [bone_names.split_name(name) for name in self.names]
        by_side = {(tuple(words), side, number): joint for joint, (words, side, number) in enumerate(split)}
        opposite = {"L": "R", "R": "L"}
        partners = np.array(
            [
                joint if side is None else by_side.get((tuple(words), opposite[side], number), -1)
                for joint, (words, side, number) in enumerate(split)
            ]
        )
        if np.any(partners < 0) or np.array_equal(partners, np.arange(self.num_joints)):
            return None
        partner_parents = np.where(self.parents[partners] < 0, -1, partners[self.parents[partners].clip(0)])
        return partners if np.array_equal(partner_parents, self.parents) else None

    def mirror_symmetry_from_pose(self, pose: np.ndarray, axis: int = 2) -> MirrorSymmetry | None:
        """The mirror image of a skeleton whose sides' bone frames are turned against each other
        (Bandai-Namco-2's), from one of its poses (local quaternions (J, 4)) that is symmetric about
        the plane where world coordinate ``axis`` is zero: a joint's mirrored global rotation is its
        partner's reflected, M G_partner M, followed by the fixed turn K_j that takes the partner's
        frame convention onto the joint's own. K_j is read off the pose, then corrected by the
        smallest turn that takes the joint's bone (its first child's offset) exactly onto the
        reflection of the partner's (the best fit where it has several children), so that the mirrored
        motion's positions are the reflection."""
        partners = self.side_partners()
        if partners is None:
            return None
        reflection = np.ones(3)
        reflection[axis] = -1.0
        reflect = np.diag(reflection)
        global_rotations = forward_kinematics(rotations.quaternion_to_matrix(np.asarray(pose)), np.zeros(3), self)[0]
        mirrored = reflect @ global_rotations[partners] @ reflect
        turns = np.swapaxes(mirrored, -1, -2) @ global_rotations
        for joint in range(self.num_joints):
            children = self.children(joint)
            if not children:
                continue
            own = self.offsets[children] @ turns[joint].T
            wanted = self.offsets[partners[children]] @ reflect
            turns[joint] = _best_turn(own, wanted) @ turns[joint]
        turns = rotations.matrix_to_quaternion(turns)
        parent_turns = turns[np.maximum(self.parents, 0)]
        parent_turns[0] = [1.0, 0.0, 0.0, 0.0]
        return MirrorSymmetry(partners, axis, turns, parent_turns)

    def mirror_symmetry(self) -> MirrorSymmetry | None:
        """How this skeleton maps onto its mirror image, or None where it does not: left and right
        joints (their sides as :func:`.bone_names.split_name` reads them) swap, and every joint's
        offset must be the reflection of its partner's through one coordinate plane of the parents'
        frames. Human3.6M's skeleton is (the plane x = 0); Bandai-Namco-2's is not (its right limbs'
        bone frames are turned against the left ones')."""
        partners = self.side_partners()
        if partners is None:
            return None
        tolerance = 1e-3 * max(float(np.abs(self.offsets[1:]).max(initial=0.0)), 1e-9)
        for axis in range(3):
            reflected = self.offsets[partners].copy()
            reflected[:, axis] *= -1
            if np.abs(reflected[1:] - self.offsets[1:]).max(initial=0.0) <= tolerance:
                return MirrorSymmetry(partners, axis)
        return None


@dataclass(frozen=True)
class MirrorSymmetry:
    """A skeleton's mirror image: ``partners[j]`` is joint j's counterpart (itself on the midline);
    positions reflect through the plane where coordinate ``axis`` is zero."""

    partners: np.ndarray  # (J,) int
    axis: int
    # (J, 4) per joint the turn K_j after the reflected partner's rotation, where the sides' bone frames differ,
    # and (J, 4) its parent's (the identity for the root)
    rest_turns: np.ndarray | None = None
    parent_rest_turns: np.ndarray | None = None


def _best_turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation matrix taking vectors ``a`` (k, 3) closest onto ``b`` (k, 3): Kabsch's fit where they
    span a plane, else the smallest turn of the one direction onto the other."""
    u, singular, vt = np.linalg.svd(b.T @ a)
    if len(a) > 1 and singular[1] > 1e-6 * singular[0]:
        return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    a, b = a[0] / np.linalg.norm(a[0]), b[0] / np.linalg.norm(b[0])
    axis = np.cross(a, b)
    sine, cosine = np.linalg.norm(axis), float(a @ b)
    if sine < 1e-12:
        return np.eye(3)  # already aligned (a half turn cannot occur between a bone and its mirror)
    return rotations.axis_angle_to_matrix(axis / sine * np.arctan2(sine, cosine))


@dataclass
class Motion:
    """A clip: root trajectory and local joint rotations on one skeleton."""

    skeleton: Skeleton
    root_positions: np.ndarray  # (T, 3), in the skeleton's units
    local_quaternions: np.ndarray  # (T, J, 4), (w, x, y, z)
    frame_time: float  # seconds per frame
    name: str = ""

    def __post_init__(self):
        self.root_positions = np.asarray(self.root_positions, dtype=np.float64)
        self.local_quaternions = np.asarray(self.local_quaternions, dtype=np.float64)
        num_frames, num_joints = self.local_quaternions.shape[:2]
        if self.local_quaternions.shape != (num_frames, self.skeleton.num_joints, 4):
            raise ValueError(f"{self.name or 'motion'}: rotations do not match the skeleton's joints")
        if self.root_positions.shape != (num_frames, 3):
            raise ValueError(f"{self.name or 'motion'}: root positions do not match the frame count")

    @property
    def num_frames(self) -> int:
        return self.local_quaternions.shape[0]

    def global_positions(self) -> np.ndarray:
        return forward_kinematics_quaternion(self.local_quaternions, self.root_positions, self.skeleton)[1]


def forward_kinematics(
    local_rotations: np.ndarray, root_positions: np.ndarray, skeleton: Skeleton
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotation matrices (..., J, 3, 3) and root positions (..., 3) ->
    global rotation matrices (..., J, 3, 3) and global positions (..., J, 3)."""
    global_rotations = [local_rotations[..., 0, :, :]]
    global_positions = [np.asarray(root_positions)]
    for joint in range(1, skeleton.num_joints):
        parent = skeleton.parents[joint]
        parent_rotation = global_rotations[parent]
        global_positions.append(global_positions[parent] + parent_rotation @ skeleton.offsets[joint])
        global_rotations.append(parent_rotation @ local_rotations[..., joint, :, :])
    return np.stack(global_rotations, axis=-3), np.stack(global_positions, axis=-2)


def forward_kinematics_quaternion(
    local_quaternions: np.ndarray, root_positions: np.ndarray, skeleton: Skeleton
) -> tuple[np.ndarray, np.ndarray]:
    """Local quaternions (..., J, 4) and root positions (..., 3) -> global quaternions (..., J, 4)
    and positions (..., J, 3). By quaternion products, so the global quaternions keep the signs the
    local ones imply (L2Q compares quaternions as they are; a detour through matrices would not)."""
    global_quaternions = [local_quaternions[..., 0, :]]
    global_positions = [np.asarray(root_positions)]
    for joint in range(1, skeleton.num_joints):
        parent = skeleton.parents[joint]
        parent_quaternion = global_quaternions[parent]
        offset = np.broadcast_to(skeleton.offsets[joint], global_positions[0].shape)
        global_positions.append(global_positions[parent] + rotations.quaternion_apply(parent_quaternion, offset))
        global_quaternions.append(rotations.quaternion_multiply(parent_quaternion, local_quaternions[..., joint, :]))
    return np.stack(global_quaternions, axis=-2), np.stack(global_positions, axis=-2)


def global_to_local_rotations(global_rotations: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Inverse kinematics for rotations: global matrices (..., J, 3, 3) -> local."""
    parent_rotations = global_rotations[..., np.maximum(skeleton.parents, 0), :, :]
    local = np.swapaxes(parent_rotations, -1, -2) @ global_rotations
    local[..., 0, :, :] = global_rotations[..., 0, :, :]
    return local


def global_to_local_quaternions(global_quaternions: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    parent_quaternions = global_quaternions[..., np.maximum(skeleton.parents, 0), :]
    local = rotations.quaternion_multiply(rotations.quaternion_invert(parent_quaternions), global_quaternions)
    local[..., 0, :] = global_quaternions[..., 0, :]
    return local
