"""Baselines every learned method is measured against (numpy only).

Both take batched arrays with time on axis -3 of the rotations:
root_positions (..., T, 3), local_quaternions (..., T, J, 4) and a known
mask (..., T, J); the root position counts as known where joint 0 is.
Known values come back unchanged.
"""

from __future__ import annotations

import numpy as np

from . import rotations

# Per frame beyond the outermost keys, the speed the first guess keeps: the motion between a joint's two
# outermost keys slows to a stop (on Human3.6M's S11 validation windows 0.8 beats 0.7, 0.75 and 0.85,
# and holding the pose, over 80 to 560 ms).
EXTRAPOLATION_DECAY = 0.8
# The cubic first guess bends a gap as if it were at most this many frames long: the slopes at a
# key say little about the middle of a long gap (on BN2 validation windows a full bend is 3-7 %
# worse than SLERP at gaps of 30-45 frames; bounded so, it ties SLERP there and keeps the 30 %
# gain at 5).
BEND_FRAMES = 12
# Where keys are at most this many frames apart, the first guess between them moves from the cubic of
# :func:`cubic_between_keys` towards the smoothest curve through the keys (:func:`smoothest_through_keys`);
# from HERMITE_GAP on it is the cubic; between the two, the move shrinks linearly. The smoothest curve bends a
# short gap as the keys around it curve, where the cubic knows only their slopes; in a long gap it carries that
# curvature too far, and so it does in a short one where the motion changes faster than the keys follow (a
# backflip keyed every 20 frames at 120 fps: 1.08x the cubic's error): it is trusted only as far as it keeps
# near the cubic, all the way where they agree, not at all where it departs from it by SMOOTHEST_DEPARTURE of
# the distance between the gap's keys (so the guess never departs from the cubic by more than a quarter of
# that). Model-free, L2P over interpolation's on train windows (BN2 every 10th window, 507; BN1 every 3rd,
# 110): in-betweening of 5 frames, the cubic 0.79x (BN2) and 0.81x (BN1), this 0.71x and 0.78x (the smoothest
# curve untrusted, 0.60x and 0.65x); keys every 5 frames 0.70x and 0.68x, this 0.62x and 0.62x (0.55x, 0.56x);
# gaps of 15 frames and more unchanged (the smoothest curve there 1.07x and 1.06x the cubic's 0.97x and 0.96x).
SMOOTHEST_GAP = 6
HERMITE_GAP = 10
SMOOTHEST_DEPARTURE = 0.1
# the second difference, whose squares summed over a curve's frames the smoothest curve through keys makes least
SECOND_DIFFERENCE = np.array([1.0, -2.0, 1.0])


def _previous_and_next_keys(known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and joint, the index of the latest known frame at or before it
    and of the earliest at or after it (-1 / T where there is none)."""
    num_frames = known.shape[-2]
    frame = np.arange(num_frames).reshape((num_frames, 1))
    previous = np.maximum.accumulate(np.where(known, frame, -1), axis=-2)
    following = np.flip(np.minimum.accumulate(np.flip(np.where(known, frame, num_frames), axis=-2), axis=-2), axis=-2)
    return previous, following


def _gather_frames(values: np.ndarray, frame_index: np.ndarray, time_axis: int) -> np.ndarray:
    return np.take_along_axis(values, np.expand_dims(frame_index, -1), axis=time_axis)


def resample(root_positions: np.ndarray, local_quaternions: np.ndarray, frames: np.ndarray):
    """Values at fractional ``frames`` (N,) by linear interpolation of positions and normalised
    interpolation of quaternions (which must be sign-continuous, as the first guess's are)."""
    last = len(root_positions) - 1
    before = np.clip(np.floor(frames).astype(np.int64), 0, last)
    after = np.minimum(before + 1, last)
    weight = np.clip(frames - before, 0.0, 1.0)[:, None]
    roots = (1.0 - weight) * root_positions[before] + weight * root_positions[after]
    quaternions = (1.0 - weight[..., None]) * local_quaternions[before] + weight[..., None] * local_quaternions[after]
    return roots, rotations.normalize_quaternion(quaternions)


def interpolate_between_keys(
    root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, SLERP between that joint's neighbouring keys; the root
    position is LERPed between the root's keys. Before a joint's first key and
    after its last, the nearest key is held; a joint with no key is left as given."""
    known = np.asarray(known, dtype=bool)
    num_frames = known.shape[-2]
    previous, following = _previous_and_next_keys(known)
    has_previous, has_following = previous >= 0, following < num_frames
    previous = np.where(has_previous, previous, following)
    following = np.where(has_following, following, previous)
    unkeyed = ~(has_previous | has_following)
    previous = np.where(unkeyed, np.arange(num_frames)[:, None], previous)
    following = np.where(unkeyed, np.arange(num_frames)[:, None], following)
    span = np.maximum(following - previous, 1)
    weight = (np.arange(num_frames)[:, None] - previous) / span

    quaternions = rotations.quaternion_slerp(
        _gather_frames(local_quaternions, previous, -3), _gather_frames(local_quaternions, following, -3), weight
    )
    root_weight = weight[..., 0:1]
    root_previous = _gather_frames(root_positions, previous[..., 0], -2)
    root_following = _gather_frames(root_positions, following[..., 0], -2)
    positions = (1.0 - root_weight) * root_previous + root_weight * root_following

    quaternions = np.where(known[..., None], local_quaternions, quaternions)
    positions = np.where(known[..., 0:1], root_positions, positions)
    return positions, quaternions


def cubic_between_keys(
    root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray, frame_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`interpolate_between_keys` bent into a cubic (Hermite) curve between a joint's keys,
    whose tangent at a key is the mean of the slopes into and out of it (the gap's own slope on a
    side without a key), as Catmull-Rom's and Blender's auto handles take theirs: the motion runs on
    into a gap and out of it instead of turning at the key. Rotations bend in the body frame of the
    SLERP, by the axis-angle difference of those slopes; a gap longer than :data:`BEND_FRAMES`
    bends as much as one of that length. ``frame_scale``: frames of these arrays per frame of the
    model's rate (4 for a 120 fps take and a 30 fps model), which those numbers of frames are in."""
    positions, quaternions = interpolate_between_keys(root_positions, local_quaternions, known)
    known = np.asarray(known, dtype=bool)
    num_frames = known.shape[-2]
    previous, following = _previous_and_next_keys(known)
    between = (previous >= 0) & (following < num_frames) & ~known
    start, end = np.clip(previous, 0, num_frames - 1), np.clip(following, 0, num_frames - 1)
    before = _at_frame(previous, start - 1)  # the key before the gap's first (-1: none)
    after = _at_frame(following, end + 1)  # the key after its last (-1 or T: none)
    has_before, has_after = before >= 0, (after >= 0) & (after < num_frames)
    before, after = np.clip(before, 0, num_frames - 1), np.clip(after, 0, num_frames - 1)
    span = np.maximum(end - start, 1)
    progress = (np.arange(num_frames)[:, None] - start) / span
    # Hermite's tangent weights at the gap's start and end, times the span (the slopes are per
    # frame), a long gap's bounded by BEND_FRAMES
    bend_span = np.minimum(span, BEND_FRAMES * frame_scale)
    start_weight = 0.5 * bend_span * progress * (1 - progress) ** 2
    end_weight = 0.5 * bend_span * progress**2 * (progress - 1)

    def rotations_at(index):
        return _gather_frames(local_quaternions, index, -3)

    def log_step(from_index, to_index):
        turn = rotations.quaternion_multiply(
            rotations.quaternion_invert(rotations_at(from_index)), rotations_at(to_index)
        )
        return rotations.quaternion_to_axis_angle(turn) / np.maximum(to_index - from_index, 1)[..., None]

    gap = log_step(start, end)
    into = np.where(has_before[..., None], log_step(before, start), gap)
    out = np.where(has_after[..., None], log_step(end, after), gap)
    bend = start_weight[..., None] * (into - gap) + end_weight[..., None] * (out - gap)
    bent = rotations.quaternion_multiply(quaternions, rotations.axis_angle_to_quaternion(bend))
    quaternions = np.where(between[..., None], bent, quaternions)

    def roots_at(index):
        return _gather_frames(root_positions, index[..., 0], -2)

    def root_step(from_index, to_index):
        return (roots_at(to_index) - roots_at(from_index)) / np.maximum(to_index - from_index, 1)[..., :1]

    root_gap = root_step(start, end)
    root_into = np.where(has_before[..., :1], root_step(before, start), root_gap)
    root_out = np.where(has_after[..., :1], root_step(end, after), root_gap)
    root_bend = start_weight[..., :1] * (root_into - root_gap) + end_weight[..., :1] * (root_out - root_gap)
    positions = np.where(between[..., :1], positions + root_bend, positions)
    return positions, quaternions


def smoothest_through_keys(values: np.ndarray, keyed: np.ndarray) -> np.ndarray:
    """values (..., T, C) and keyed (..., T, C) -> (..., T, C): per channel, the curve through its keyed
    values whose squared second differences sum to the least (a natural cubic spline in frames: a cubic
    between keys whose acceleration runs on continuously through them; straight beyond the outermost keys).
    A channel with fewer than two keys comes back as given."""
    values = np.asarray(values, dtype=np.float64)
    num_frames = values.shape[-2]
    if num_frames < 3:
        return values.copy()
    columns = np.moveaxis(values, -2, 0).reshape(num_frames, -1)
    fixed = np.moveaxis(np.broadcast_to(keyed, values.shape), -2, 0).reshape(num_frames, -1)
    fixed = fixed | (fixed.sum(axis=0) < 2)
    band = np.zeros((num_frames, 5))  # the normal equations' rows, as offsets -2..2 from the diagonal
    for a in range(3):
        for b in range(3):
            band[a : num_frames - 2 + a, 2 + b - a] += SECOND_DIFFERENCE[a] * SECOND_DIFFERENCE[b]
    identity_row = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    # channels keyed alike (a joint's four quaternion components, a take's joints keyed together) share one system
    patterns, pattern_of_column = np.unique(fixed, axis=1, return_inverse=True)
    band = np.where(patterns[:, None, :], identity_row[None, :, None], band[:, :, None])
    solved = _solve_pentadiagonal(band, np.where(fixed, columns, 0.0), pattern_of_column.ravel())
    return np.moveaxis(solved.reshape(num_frames, *values.shape[:-2], values.shape[-1]), 0, -2)


def _solve_pentadiagonal(band: np.ndarray, right: np.ndarray, system_of_column: np.ndarray) -> np.ndarray:
    """band (T, 5, S): S systems' rows as offsets -2..2 from the diagonal; right (T, C), column c solved by
    system ``system_of_column[c]`` -> the solution (T, C), by elimination without pivoting: the rows of free
    values are normal equations of a positive definite problem and those of fixed values the identity, so
    every pivot is positive."""
    band, right = band.copy(), right.copy()
    num_frames = len(right)
    for frame in range(num_frames):
        for below in (1, 2)[: num_frames - 1 - frame]:
            factor = band[frame + below, 2 - below] / band[frame, 2]
            band[frame + below, 2 - below : 5 - below] -= factor * band[frame, 2:]
            right[frame + below] -= factor[system_of_column] * right[frame]
    solution = np.zeros_like(right)
    for frame in range(num_frames - 1, -1, -1):
        row = band[frame][:, system_of_column]
        ahead = right[frame] - row[3] * solution[min(frame + 1, num_frames - 1)]
        if frame + 2 < num_frames:
            ahead -= row[4] * solution[frame + 2]
        solution[frame] = ahead / row[2]
    return solution


def _smoothest_in_short_gaps(root_positions, local_quaternions, known, positions, quaternions, frame_scale: float):
    """The cubic guess (``positions``, ``quaternions``) moved towards the smoothest curve through the keys
    in gaps shorter than :data:`HERMITE_GAP` frames of the model's rate, fully in those of at most
    :data:`SMOOTHEST_GAP`, as far as that curve keeps near it (:data:`SMOOTHEST_DEPARTURE`); rotations as
    quaternion components, made sign-continuous along each joint's keys."""
    num_frames = known.shape[-2]
    previous, following = _previous_and_next_keys(known)
    between = (previous >= 0) & (following < num_frames) & ~known
    span = (following - previous) / frame_scale
    weight = np.where(between, np.clip((HERMITE_GAP - span) / (HERMITE_GAP - SMOOTHEST_GAP), 0.0, 1.0), 0.0)
    if not weight.any():
        return positions, quaternions
    # every frame holds its joint's latest key (the first before it), so that the keys' signs follow one another
    latest = np.clip(np.where(previous >= 0, previous, following), 0, num_frames - 1)
    held = np.moveaxis(_gather_frames(local_quaternions, latest, -3), -3, 0)
    keys = np.moveaxis(rotations.remove_quaternion_sign_flips(held), 0, -3)
    channels = np.concatenate([root_positions, keys.reshape(*keys.shape[:-2], -1)], axis=-1)
    keyed = np.concatenate([np.repeat(known[..., :1], 3, axis=-1), np.repeat(known, 4, axis=-1)], axis=-1)
    smoothest = smoothest_through_keys(channels, keyed)
    smoothest_quaternions = rotations.normalize_quaternion(smoothest[..., 3:].reshape(quaternions.shape))
    smoothest_quaternions *= np.where((smoothest_quaternions * quaternions).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    start, end = np.clip(previous, 0, num_frames - 1), np.clip(following, 0, num_frames - 1)
    key_turn = rotations.quaternion_angle_between(
        _gather_frames(local_quaternions, start, -3), _gather_frames(local_quaternions, end, -3)
    )
    turn_weight = _trust(rotations.quaternion_angle_between(smoothest_quaternions, quaternions), key_turn)
    key_step = np.linalg.norm(
        _gather_frames(root_positions, end[..., 0], -2) - _gather_frames(root_positions, start[..., 0], -2), axis=-1
    )
    step_weight = _trust(np.linalg.norm(smoothest[..., :3] - positions, axis=-1), key_step)
    turn_weight, step_weight = weight * turn_weight, weight[..., 0] * step_weight
    blended = rotations.normalize_quaternion(
        quaternions + turn_weight[..., None] * (smoothest_quaternions - quaternions)
    )
    quaternions = np.where(turn_weight[..., None] > 0, blended, quaternions)
    moved = positions + step_weight[..., None] * (smoothest[..., :3] - positions)
    positions = np.where(step_weight[..., None] > 0, moved, positions)
    return positions, quaternions


def _trust(departure: np.ndarray, key_distance: np.ndarray) -> np.ndarray:
    """1 where the smoothest curve keeps to the cubic, falling to 0 where it departs from it by
    :data:`SMOOTHEST_DEPARTURE` of the distance between the gap's keys."""
    return np.clip(1.0 - departure / np.maximum(SMOOTHEST_DEPARTURE * key_distance, 1e-12), 0.0, 1.0)


def _damped_frames(frames_beyond: np.ndarray, decay: float) -> np.ndarray:
    """How many frames of the last key's velocity a frame ``frames_beyond`` past it has moved by."""
    return decay * (1.0 - decay**frames_beyond) / (1.0 - decay)


def first_guess(
    root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray, frame_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """The guess a model corrects: :func:`cubic_between_keys` between keys, in short gaps moved towards the
    smoothest curve through the keys (:data:`SMOOTHEST_GAP`); after a joint's
    last key (before its first) the motion between its two outermost keys goes on, slowing by
    :data:`EXTRAPOLATION_DECAY` per frame (of the model's rate: see :func:`cubic_between_keys` for
    ``frame_scale``), so that a prediction starts from moving poses. A joint with a single key holds it."""
    positions, quaternions = cubic_between_keys(root_positions, local_quaternions, known, frame_scale)
    known = np.asarray(known, dtype=bool)
    positions, quaternions = _smoothest_in_short_gaps(
        root_positions, local_quaternions, known, positions, quaternions, frame_scale
    )
    num_frames = known.shape[-2]
    frame = np.arange(num_frames)[:, None]
    previous, following = _previous_and_next_keys(known)
    for outer, inner, beyond in (
        (previous[..., -1:, :], _at_frame(previous, previous[..., -1:, :] - 1), frame - previous[..., -1:, :]),
        (following[..., :1, :], _at_frame(following, following[..., :1, :] + 1), following[..., :1, :] - frame),
    ):
        moving = (outer >= 0) & (outer < num_frames) & (inner >= 0) & (inner < num_frames) & (inner != outer)
        outer_index, inner_index = np.clip(outer, 0, num_frames - 1), np.clip(inner, 0, num_frames - 1)
        outer_rotation = _gather_frames(local_quaternions, outer_index, -3)  # (..., 1, J, 4)
        inner_rotation = _gather_frames(local_quaternions, inner_index, -3)
        span = np.where(moving, np.abs(outer - inner), 1)[..., None]
        turn = rotations.quaternion_multiply(outer_rotation, rotations.quaternion_invert(inner_rotation))
        velocity = rotations.quaternion_to_axis_angle(turn) / span
        steps = _damped_frames(np.maximum(beyond, 0), EXTRAPOLATION_DECAY ** (1.0 / frame_scale))[..., None]
        continued = rotations.quaternion_multiply(rotations.axis_angle_to_quaternion(velocity * steps), outer_rotation)
        outside = moving & (beyond > 0)
        quaternions = np.where(outside[..., None], continued, quaternions)

        outer_root = _gather_frames(root_positions, outer_index[..., 0], -2)  # (..., 1, 3)
        inner_root = _gather_frames(root_positions, inner_index[..., 0], -2)
        continued_root = outer_root + (outer_root - inner_root) / span[..., 0, :] * steps[..., 0, :]
        positions = np.where(outside[..., :1], continued_root, positions)
    return positions, quaternions


def _at_frame(index: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """index (..., T, J) read at frame (..., 1 or T, J), which may lie outside 0..T-1 (then -1)."""
    num_frames = index.shape[-2]
    inside = (frame >= 0) & (frame < num_frames)
    return np.where(inside, np.take_along_axis(index, np.clip(frame, 0, num_frames - 1), axis=-2), -1)


def zero_velocity(
    root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Holds the latest known pose (per joint) until the next key; frames
    before a joint's first key hold that key."""
    known = np.asarray(known, dtype=bool)
    num_frames = known.shape[-2]
    previous, following = _previous_and_next_keys(known)
    source = np.where(previous >= 0, previous, following)
    source = np.where(source < num_frames, source, np.arange(num_frames)[:, None])
    quaternions = _gather_frames(local_quaternions, source, -3)
    positions = _gather_frames(root_positions, source[..., 0], -2)
    quaternions = np.where(known[..., None], local_quaternions, quaternions)
    positions = np.where(known[..., 0:1], root_positions, positions)
    return positions, quaternions
