"""Forward and inverse kinematics in torch (numpy twins in :mod:`.skeleton`)."""

from __future__ import annotations

import torch

from ..motion.skeleton import MirrorSymmetry, Skeleton
from . import rotations_torch


def forward_kinematics(
    local_rotations: torch.Tensor, root_positions: torch.Tensor, parents, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotation matrices (..., J, 3, 3), root positions (..., 3), parent
    indices (J,) and offsets (J, 3) or (..., J, 3) -> global rotation matrices
    (..., J, 3, 3) and global positions (..., J, 3). Differentiable."""
    parents = [int(p) for p in parents]
    offsets = torch.as_tensor(offsets, dtype=local_rotations.dtype, device=local_rotations.device)
    global_rotations = [local_rotations[..., 0, :, :]]
    global_positions = [root_positions]
    for joint in range(1, len(parents)):
        parent = parents[joint]
        parent_rotation = global_rotations[parent]
        offset = offsets[..., joint, :, None]
        global_positions.append(global_positions[parent] + (parent_rotation @ offset)[..., 0])
        global_rotations.append(parent_rotation @ local_rotations[..., joint, :, :])
    return torch.stack(global_rotations, dim=-3), torch.stack(global_positions, dim=-2)


def forward_kinematics_quaternion(
    local_quaternions: torch.Tensor, root_positions: torch.Tensor, skeleton: Skeleton
) -> tuple[torch.Tensor, torch.Tensor]:
    """By quaternion products, keeping the signs the local quaternions imply, as the numpy twin does."""
    offsets = torch.as_tensor(skeleton.offsets, dtype=local_quaternions.dtype, device=local_quaternions.device)
    global_quaternions = [local_quaternions[..., 0, :]]
    global_positions = [root_positions]
    for joint in range(1, skeleton.num_joints):
        parent = int(skeleton.parents[joint])
        parent_quaternion = global_quaternions[parent]
        offset = offsets[joint].expand_as(root_positions)
        global_positions.append(global_positions[parent] + rotations_torch.quaternion_apply(parent_quaternion, offset))
        global_quaternions.append(
            rotations_torch.quaternion_multiply(parent_quaternion, local_quaternions[..., joint, :])
        )
    return torch.stack(global_quaternions, dim=-2), torch.stack(global_positions, dim=-2)


def global_to_local_rotations(global_rotations: torch.Tensor, parents) -> torch.Tensor:
    parent_index = torch.as_tensor([max(int(p), 0) for p in parents], device=global_rotations.device)
    local = global_rotations[..., parent_index, :, :].transpose(-1, -2) @ global_rotations
    return torch.cat([global_rotations[..., :1, :, :], local[..., 1:, :, :]], dim=-3)


def global_to_local_quaternions(global_quaternions: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    parent_index = torch.as_tensor(skeleton.parents.clip(min=0), device=global_quaternions.device)
    parent_quaternions = global_quaternions[..., parent_index, :]
    local = rotations_torch.quaternion_multiply(
        rotations_torch.quaternion_invert(parent_quaternions), global_quaternions
    )
    return torch.cat([global_quaternions[..., :1, :], local[..., 1:, :]], dim=-2)


def mirror_motion(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, symmetry: MirrorSymmetry
) -> tuple[torch.Tensor, torch.Tensor]:
    """The mirror image of a motion, root positions (..., 3) and local quaternions (..., J, 4): left
    and right joints swap, and every rotation and the root's path reflect through the symmetry's
    plane. A rotation reflected through the plane normal to an axis keeps its turn about that axis
    and reverses the other two, so the quaternion's other two vector components change sign."""
    position_sign = torch.ones(3, dtype=root_positions.dtype, device=root_positions.device)
    position_sign[symmetry.axis] = -1
    quaternion_sign = torch.cat([position_sign.new_ones(1), -position_sign]).to(local_quaternions)
    partners = torch.as_tensor(symmetry.partners, device=local_quaternions.device)
    mirrored = local_quaternions[..., partners, :] * quaternion_sign
    if symmetry.rest_turns is None:
        return root_positions * position_sign, mirrored
    # local rotation K_parent^-1 (M L_partner M) K_j, from the global M G_partner M K_j of every joint
    turns, parent_turns = (
        torch.as_tensor(value, dtype=local_quaternions.dtype, device=local_quaternions.device)
        for value in (symmetry.rest_turns, symmetry.parent_rest_turns)
    )
    mirrored = rotations_torch.quaternion_multiply(
        rotations_torch.quaternion_invert(parent_turns), rotations_torch.quaternion_multiply(mirrored, turns)
    )
    return root_positions * position_sign, mirrored
