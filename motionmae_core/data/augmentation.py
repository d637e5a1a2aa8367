"""Training windows made to look like motion the data set lacks.

Bandai-Namco-2 is one actor at one frame rate, always travelling, and an animator's take is rarely like
it: in-place cycles, slower moves, the other hand waving, limbs twisted as another rig's conventions or its IK
solver twist them. Each function here takes a batch of windows
(root positions (B, T, 3), local quaternions (B, T, J, 4)) and gives back new ones on the same skeleton;
:func:`augment_batch` applies each to a random share of a batch. The model puts every window in the
canonical frame of its first guess before it sees it, so nothing here needs to keep that frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..model import rotations_torch
from ..model.kinematics_torch import mirror_motion
from ..motion.skeleton import MirrorSymmetry, Skeleton, forward_kinematics_quaternion


@dataclass(frozen=True)
class Augmentation:
    """The share of a batch each change is applied to (independently), and its range."""

    mirror: float = 0.5  # where the skeleton has a mirror image
    slow_down: float = 0.25
    slowest: float = 0.5  # the motion played at 0.5x-1x its speed
    in_place: float = 0.15
    retwist: float = 0.5
    largest_twist_degrees: float = 20.0


NO_AUGMENTATION = Augmentation(mirror=0.0, slow_down=0.0, in_place=0.0, retwist=0.0)


def mirror_symmetry(skeleton: Skeleton, natural_pose: np.ndarray | None) -> MirrorSymmetry | None:
    """The skeleton's mirror image: by its offsets where they are reflections of each other
    (Human3.6M), else through the plane its natural pose is symmetric about (Bandai-Namco-2), the one
    across which its left and right joints lie apart."""
    symmetry = skeleton.mirror_symmetry()
    if symmetry is not None or natural_pose is None:
        return symmetry
    partners = skeleton.side_partners()
    if partners is None:
        return None
    _, positions = forward_kinematics_quaternion(natural_pose, np.zeros(3), skeleton)
    sides = partners != np.arange(skeleton.num_joints)
    across = np.abs(positions[sides] - positions[partners[sides]]).sum(axis=0)
    return skeleton.mirror_symmetry_from_pose(natural_pose, axis=int(across.argmax()))


def slowed_down(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, speed: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows played at ``speed`` (B,) in (0, 1]: frame t shows time t * speed of the window, between
    frames by linear interpolation of the root and normalised interpolation of the (sign-continuous)
    quaternions."""
    frames = root_positions.shape[1]
    time = torch.arange(frames, dtype=root_positions.dtype, device=root_positions.device) * speed[:, None]
    before = time.floor().long().clamp(max=frames - 1)
    after = (before + 1).clamp(max=frames - 1)
    weight = (time - before)[..., None]
    batch = torch.arange(len(speed), device=root_positions.device)[:, None]
    roots = torch.lerp(root_positions[batch, before], root_positions[batch, after], weight)
    quaternions = torch.lerp(local_quaternions[batch, before], local_quaternions[batch, after], weight[..., None])
    return roots, rotations_torch.normalize_quaternion(quaternions)


def in_place(root_positions: torch.Tensor, vertical_axis: int = 1) -> torch.Tensor:
    """Root positions (B, T, 3) with the straight line from the first frame's ground position to the
    last frame's taken out: a cycle animated in place, its sway kept."""
    frames = root_positions.shape[1]
    progress = torch.linspace(0.0, 1.0, frames, dtype=root_positions.dtype, device=root_positions.device)
    travel = (root_positions[:, -1:] - root_positions[:, :1]) * progress[None, :, None]
    travel[..., vertical_axis] = 0.0
    return root_positions - travel


def twist_axes(skeleton: Skeleton) -> np.ndarray:
    """(J, 3): for each joint with one child, the unit axis from it to that child in its own frame (the axis it
    can turn about without moving any joint); zero for the others (the root, branching joints, end joints)."""
    axes = np.zeros((skeleton.num_joints, 3))
    for joint in range(skeleton.num_joints):
        children = np.flatnonzero(np.asarray(skeleton.parents) == joint)
        if len(children) == 1 and np.linalg.norm(skeleton.offsets[children[0]]) > 1e-9:
            axes[joint] = skeleton.offsets[children[0]] / np.linalg.norm(skeleton.offsets[children[0]])
    return axes


def retwisted(local_quaternions: torch.Tensor, parents, axes: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Local quaternions (B, T, J, 4) with each joint turned about its ``axes`` (J, 3) by ``angles`` (B, J)
    radians and its child turned back, so that every joint lands where it did: the same motion as a rig with
    other twist conventions (another rig's rest rolls, the twist an IK solver gives a limb) would hold it."""
    twists = rotations_torch.axis_angle_to_quaternion(angles[..., None] * axes)  # (B, J, 4)
    parent_index = torch.as_tensor([max(parent, 0) for parent in parents], device=twists.device)
    parent_twists = twists[:, parent_index]
    parent_twists[:, [joint for joint, parent in enumerate(parents) if parent < 0]] = twists.new_tensor([1.0, 0, 0, 0])
    turned = rotations_torch.quaternion_multiply(local_quaternions, twists[:, None])
    return rotations_torch.quaternion_multiply(rotations_torch.quaternion_invert(parent_twists)[:, None], turned)


def augment_batch(
    root_positions: torch.Tensor,
    local_quaternions: torch.Tensor,
    settings: Augmentation,
    symmetry: MirrorSymmetry | None,
    generator: torch.Generator,
    skeleton: Skeleton | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each change of ``settings`` applied to its share of the batch, drawn with ``generator`` (the twists
    only where the ``skeleton`` is given)."""
    count, device = root_positions.shape[0], root_positions.device

    def chosen(share: float) -> torch.Tensor:
        return (torch.rand(count, generator=generator) < share).to(device)

    mirrored, slowed, placed = chosen(settings.mirror), chosen(settings.slow_down), chosen(settings.in_place)
    speed = (settings.slowest + (1.0 - settings.slowest) * torch.rand(count, generator=generator)).to(root_positions)
    if symmetry is not None and settings.mirror > 0:
        mirror_root, mirror_quaternions = mirror_motion(root_positions, local_quaternions, symmetry)
        root_positions = torch.where(mirrored[:, None, None], mirror_root, root_positions)
        local_quaternions = torch.where(mirrored[:, None, None, None], mirror_quaternions, local_quaternions)
    if settings.slow_down > 0:
        slow_root, slow_quaternions = slowed_down(root_positions, local_quaternions, speed)
        root_positions = torch.where(slowed[:, None, None], slow_root, root_positions)
        local_quaternions = torch.where(slowed[:, None, None, None], slow_quaternions, local_quaternions)
    if settings.in_place > 0:
        root_positions = torch.where(placed[:, None, None], in_place(root_positions), root_positions)
    if settings.retwist > 0 and skeleton is not None:
        twisted = chosen(settings.retwist)
        largest = np.radians(settings.largest_twist_degrees)
        angles = (2.0 * torch.rand(count, skeleton.num_joints, generator=generator) - 1.0) * largest
        angles = torch.where(twisted[:, None], angles.to(device), 0.0).to(local_quaternions)
        axes = torch.as_tensor(twist_axes(skeleton), dtype=local_quaternions.dtype, device=device)
        local_quaternions = retwisted(local_quaternions, skeleton.parents, axes, angles)
    return root_positions, local_quaternions
