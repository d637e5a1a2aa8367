"""A window as the engine hands it to a model, made in torch for training.

At inference the engine (numpy) fills every unknown value with a first guess,
a cubic curve between keys and damped extrapolation beyond them, and puts
each window in the canonical frame of that guess (:mod:`motionmae_core.motion.framing`). Training does the same here, on
batches of ground-truth windows and their known masks, so that the model
never learns from anything it will not have at inference: the centre and
facing of a window come from the keys and the guess, not from the hidden
ground truth. Tests hold these functions equal to the numpy ones.
"""

from __future__ import annotations

import torch

from ..motion.baselines import (
    BEND_FRAMES,
    EXTRAPOLATION_DECAY,
    HERMITE_GAP,
    SECOND_DIFFERENCE,
    SMOOTHEST_DEPARTURE,
    SMOOTHEST_GAP,
)
from ..motion.framing import FACING_AXIS
from . import rotations_torch


def previous_and_next_keys(known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """known (B, T, J) -> per frame and joint the latest known frame at or before it and the
    earliest at or after it (-1 / T where there is none)."""
    frames = known.shape[1]
    frame = torch.arange(frames, device=known.device)[:, None]
    previous = torch.cummax(torch.where(known, frame, -1), dim=1).values
    following = torch.cummin(torch.where(known, frame, frames).flip(1), dim=1).values.flip(1)
    return previous, following


def _at_frame(index: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
    """index (B, T, J) read at frame ``at`` (B, 1 or T, J), which may lie outside 0..T-1 (then -1)."""
    frames = index.shape[1]
    inside = (at >= 0) & (at < frames)
    return torch.where(inside, torch.gather(index, 1, at.clamp(0, frames - 1)), -1)


def _frames_of(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values (B, T, ..., C) at frames index (B, T', ...) -> (B, T', ..., C)."""
    return torch.gather(values, 1, index[..., None].expand(*index.shape, values.shape[-1]))


def interpolate_between_keys(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, known: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Root positions (B, T, 3), local quaternions (B, T, J, 4), known (B, T, J) -> the same with
    every unknown value replaced as :func:`motionmae_core.motion.baselines.interpolate_between_keys`
    does: SLERP per joint between its neighbouring keys, LERP of the root position, the nearest
    key held before the first and after the last; a joint with no key keeps its values."""
    frames = known.shape[1]
    previous, following = previous_and_next_keys(known)
    has_previous, has_following = previous >= 0, following < frames
    previous = torch.where(has_previous, previous, following)
    following = torch.where(has_following, following, previous)
    frame = torch.arange(frames, device=known.device)[:, None].expand_as(previous)
    unkeyed = ~(has_previous | has_following)
    previous = torch.where(unkeyed, frame, previous)
    following = torch.where(unkeyed, frame, following)
    weight = (frame - previous).to(local_quaternions.dtype) / (following - previous).clamp_min(1)

    quaternions = rotations_torch.quaternion_slerp(
        _frames_of(local_quaternions, previous), _frames_of(local_quaternions, following), weight
    )
    root_weight = weight[..., :1]
    positions = (1 - root_weight) * _frames_of(root_positions, previous[..., 0]) + root_weight * _frames_of(
        root_positions, following[..., 0]
    )
    quaternions = torch.where(known[..., None], local_quaternions, quaternions)
    positions = torch.where(known[..., :1], root_positions, positions)
    return positions, quaternions


def cubic_between_keys(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, known: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`motionmae_core.motion.baselines.cubic_between_keys` in torch: interpolation between keys bent
    into a Hermite curve whose tangent at a key is the mean of the slopes into and out of it."""
    positions, quaternions = interpolate_between_keys(root_positions, local_quaternions, known)
    frames = known.shape[1]
    previous, following = previous_and_next_keys(known)
    between = (previous >= 0) & (following < frames) & ~known
    start, end = previous.clamp(0, frames - 1), following.clamp(0, frames - 1)
    before, after = _at_frame(previous, start - 1), _at_frame(following, end + 1)
    has_before, has_after = before >= 0, (after >= 0) & (after < frames)
    before, after = before.clamp(0, frames - 1), after.clamp(0, frames - 1)
    span = (end - start).clamp_min(1).to(local_quaternions.dtype)
    frame = torch.arange(frames, device=known.device)[:, None]
    progress = (frame - start) / span
    bend_span = span.clamp_max(BEND_FRAMES)
    start_weight = 0.5 * bend_span * progress * (1 - progress) ** 2
    end_weight = 0.5 * bend_span * progress**2 * (progress - 1)

    def log_step(from_index, to_index):
        turn = rotations_torch.quaternion_multiply(
            rotations_torch.quaternion_invert(_frames_of(local_quaternions, from_index)),
            _frames_of(local_quaternions, to_index),
        )
        steps = (to_index - from_index).clamp_min(1).to(local_quaternions.dtype)
        return rotations_torch.quaternion_to_axis_angle(turn) / steps[..., None]

    gap = log_step(start, end)
    into = torch.where(has_before[..., None], log_step(before, start), gap)
    out = torch.where(has_after[..., None], log_step(end, after), gap)
    bend = start_weight[..., None] * (into - gap) + end_weight[..., None] * (out - gap)
    bent = rotations_torch.quaternion_multiply(quaternions, rotations_torch.axis_angle_to_quaternion(bend))
    quaternions = torch.where(between[..., None], bent, quaternions)

    def root_step(from_index, to_index):
        steps = (to_index - from_index).clamp_min(1).to(root_positions.dtype)[..., None]
        return (_frames_of(root_positions, to_index) - _frames_of(root_positions, from_index)) / steps

    root_gap = root_step(start[..., 0], end[..., 0])
    root_into = torch.where(has_before[..., :1], root_step(before[..., 0], start[..., 0]), root_gap)
    root_out = torch.where(has_after[..., :1], root_step(end[..., 0], after[..., 0]), root_gap)
    root_bend = start_weight[..., :1] * (root_into - root_gap) + end_weight[..., :1] * (root_out - root_gap)
    positions = torch.where(between[..., :1], positions + root_bend, positions)
    return positions, quaternions


def smoothest_through_keys(values: torch.Tensor, keyed: torch.Tensor) -> torch.Tensor:
    """:func:`motionmae_core.motion.baselines.smoothest_through_keys` in torch, on windows: values and
    keyed (B, T, C) -> (B, T, C), each channel's least squared second differences through its keys (a
    dense solve: a window is short)."""
    frames = values.shape[1]
    if frames < 3:
        return values.clone()
    rows = torch.arange(frames - 2, device=values.device)
    difference = torch.zeros(frames - 2, frames, dtype=values.dtype, device=values.device)
    for step, weight in enumerate(SECOND_DIFFERENCE.tolist()):
        difference[rows, rows + step] = weight
    fixed = (keyed | (keyed.sum(1, keepdim=True) < 2)).transpose(1, 2)  # (B, C, T)
    identity = torch.eye(frames, dtype=values.dtype, device=values.device)
    system = torch.where(fixed[..., None], identity, difference.T @ difference)
    right = torch.where(fixed, values.transpose(1, 2), 0.0)[..., None]
    return torch.linalg.solve(system, right)[..., 0].transpose(1, 2)


def _trust(departure: torch.Tensor, key_distance: torch.Tensor) -> torch.Tensor:
    """:func:`motionmae_core.motion.baselines._trust` in torch."""
    return (1.0 - departure / (SMOOTHEST_DEPARTURE * key_distance).clamp_min(1e-12)).clamp(0.0, 1.0)


def _smoothest_in_short_gaps(root_positions, local_quaternions, known, positions, quaternions):
    """:func:`motionmae_core.motion.baselines._smoothest_in_short_gaps` in torch (at the model's rate)."""
    frames = known.shape[1]
    previous, following = previous_and_next_keys(known)
    between = (previous >= 0) & (following < frames) & ~known
    span = (following - previous).to(positions.dtype)
    weight = ((HERMITE_GAP - span) / (HERMITE_GAP - SMOOTHEST_GAP)).clamp(0.0, 1.0)
    weight = torch.where(between, weight, 0.0)
    if not weight.any():
        return positions, quaternions
    latest = torch.where(previous >= 0, previous, following).clamp(0, frames - 1)
    held = _frames_of(local_quaternions, latest)  # every frame its joint's latest key
    keys = rotations_torch.remove_quaternion_sign_flips(held.transpose(0, 1)).transpose(0, 1)
    channels = torch.cat([root_positions, keys.flatten(-2)], dim=-1)
    keyed = torch.cat([known[..., :1].expand(*known.shape[:2], 3), known.repeat_interleave(4, dim=-1)], dim=-1)
    smoothest = smoothest_through_keys(channels, keyed)
    smoothest_quaternions = rotations_torch.normalize_quaternion(smoothest[..., 3:].reshape(quaternions.shape))
    opposite = (smoothest_quaternions * quaternions).sum(-1, keepdim=True) < 0
    smoothest_quaternions = torch.where(opposite, -smoothest_quaternions, smoothest_quaternions)
    start, end = previous.clamp(0, frames - 1), following.clamp(0, frames - 1)
    key_turn = rotations_torch.quaternion_angle_between(
        _frames_of(local_quaternions, start), _frames_of(local_quaternions, end)
    )
    turn_weight = weight * _trust(
        rotations_torch.quaternion_angle_between(smoothest_quaternions, quaternions), key_turn
    )
    key_step = (_frames_of(root_positions, end[..., 0]) - _frames_of(root_positions, start[..., 0])).norm(dim=-1)
    step_weight = weight[..., 0] * _trust((smoothest[..., :3] - positions).norm(dim=-1), key_step)
    blended = rotations_torch.normalize_quaternion(
        quaternions + turn_weight[..., None] * (smoothest_quaternions - quaternions)
    )
    quaternions = torch.where(turn_weight[..., None] > 0, blended, quaternions)
    moved = positions + step_weight[..., None] * (smoothest[..., :3] - positions)
    positions = torch.where(step_weight[..., None] > 0, moved, positions)
    return positions, quaternions


def first_guess(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, known: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`motionmae_core.motion.baselines.first_guess` in torch: the cubic between keys, in short gaps
    moved towards the smoothest curve through the keys, and beyond a joint's outermost keys the motion
    between its two outermost keys, slowing down."""
    positions, quaternions = cubic_between_keys(root_positions, local_quaternions, known)
    positions, quaternions = _smoothest_in_short_gaps(root_positions, local_quaternions, known, positions, quaternions)
    frames = known.shape[1]
    frame = torch.arange(frames, device=known.device)[:, None]
    previous, following = previous_and_next_keys(known)
    last, first = previous[:, -1:], following[:, :1]  # (B, 1, J)

    decay = torch.tensor(EXTRAPOLATION_DECAY, dtype=local_quaternions.dtype, device=known.device)
    for outer, inner, beyond in (
        (last, _at_frame(previous, last - 1), frame - last),
        (first, _at_frame(following, first + 1), first - frame),
    ):
        moving = (outer >= 0) & (outer < frames) & (inner >= 0) & (inner < frames) & (inner != outer)
        outer_index, inner_index = outer.clamp(0, frames - 1), inner.clamp(0, frames - 1)
        outer_rotation = _frames_of(local_quaternions, outer_index)  # (B, 1, J, 4)
        inner_rotation = _frames_of(local_quaternions, inner_index)
        span = torch.where(moving, (outer - inner).abs(), 1)[..., None].to(local_quaternions.dtype)
        turn = rotations_torch.quaternion_multiply(outer_rotation, rotations_torch.quaternion_invert(inner_rotation))
        velocity = rotations_torch.quaternion_to_axis_angle(turn) / span
        steps = (decay * (1 - decay ** beyond.clamp_min(0)) / (1 - decay))[..., None]
        continued = rotations_torch.quaternion_multiply(
            rotations_torch.axis_angle_to_quaternion(velocity * steps), outer_rotation
        )
        outside = moving & (beyond > 0)
        quaternions = torch.where(outside[..., None], continued, quaternions)

        outer_root = _frames_of(root_positions, outer_index[..., 0])  # (B, 1, 3)
        inner_root = _frames_of(root_positions, inner_index[..., 0])
        continued_root = outer_root + (outer_root - inner_root) / span[:, :, 0] * steps[:, :, 0]
        positions = torch.where(outside[..., :1], continued_root, positions)
    return positions, quaternions


def canonical_transform(
    root_positions: torch.Tensor, root_quaternions: torch.Tensor, reference_frame: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Root positions (B, T, 3) and root quaternions (B, T, 4) -> the (offset (B, 3), turn (B, 4))
    of :func:`motionmae_core.motion.framing.canonical_transform` with the centre over all frames."""
    centre = root_positions.mean(dim=1)
    offset = torch.stack([-centre[:, 0], torch.zeros_like(centre[:, 0]), -centre[:, 2]], dim=-1)
    reference = root_quaternions[:, reference_frame]
    axis = torch.as_tensor(FACING_AXIS, dtype=reference.dtype, device=reference.device).expand(len(reference), 3)
    facing = rotations_torch.quaternion_apply(reference, axis)
    half_yaw = 0.5 * torch.atan2(facing[:, 2], facing[:, 0])
    zero = torch.zeros_like(half_yaw)
    return offset, torch.stack([half_yaw.cos(), zero, half_yaw.sin(), zero], dim=-1)


def apply_transform(
    root_positions: torch.Tensor, local_quaternions: torch.Tensor, offset: torch.Tensor, turn: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Moves windows (B, T, 3), (B, T, J, 4) by ``offset`` (B, 3), then turns them by ``turn`` (B, 4)
    about the vertical axis through the origin."""
    turn_per_frame = turn[:, None].expand(*root_positions.shape[:2], 4)
    positions = rotations_torch.quaternion_apply(turn_per_frame, root_positions + offset[:, None])
    quaternions = local_quaternions.clone()
    quaternions[:, :, 0] = rotations_torch.quaternion_multiply(turn_per_frame, local_quaternions[:, :, 0])
    return positions, quaternions
