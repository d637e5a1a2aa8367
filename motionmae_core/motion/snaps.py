"""A fill must not snap a bone round where the curves it replaces turn it smoothly.

A model far from its training data (an in-place run, say) can put the frame next to a key in a pose the key
is not near: the bone then turns 40-55 degrees in one frame, which an animator sees at once and no curve
through the same keys does. :func:`without_new_snaps` takes such a joint, in such a gap between its keys, back
towards the base it was weighed against (the take's curves, or the first guess) and, where that is not enough,
on towards the even turn from one key to the next, until it turns no more in a frame than SNAP_DEGREES or that
even turn's per frame: no more than the keys make any motion through them turn in some frame of the gap (the
turns along a gap add up to at least the turn between its keys), so no snap the motion the keys were taken from
lacks. Beyond a joint's outermost keys, where no key bounds it, the base's own largest turn there is allowed;
and a gap where the fill is the base is left as it is (the take's own curves, where the model was not trusted).
Where the base is the take's own curves (the animator's), a gap may also turn a bone as far as they turn it
there: that turn is what the animator already has, and taking it out of a fill that all but keeps the curves
made a take worse than its keys (a Bandai-Namco-1 kick on another body keyed every 10 frames, the model kept at
under 1 %, where the curves turn the neck, an arm and the kicking leg 30-36 degrees in a frame as the body spins,
the mocap up to 30: taken to the even turn between the keys, 1.19x the curves' error). Not where the base is the
first guess (short gaps): there the curves' turns are not what the fill was made from, and Blender's Bezier
curves through keys every 5 frames turn a Bandai-Namco run's bones by over 30 degrees where the mocap does not.
Turns are of the bones' world rotations, as an animator sees them, and so is the way back (a foot's local
rotation taken back alone still snaps with its shin); the joints are taken from the root down, each on its
parent's final rotations.
"""

from __future__ import annotations

import numpy as np

from . import rotations
from .skeleton import Skeleton, forward_kinematics_quaternion

# A one-frame turn larger than this (at the take's rate) is a snap unless the keys around it force it.
SNAP_DEGREES = 30.0
# The shares of the rotation tried, in turn, on each way back (towards the base, then towards the even turn).
SHARES_TRIED = (0.75, 0.5, 0.25, 0.0)
# Slack for rounding in the even turn's own per-frame turns, in degrees.
ROUNDING_DEGREES = 1e-6
# Rotations whose quaternions' dot product is within this of 1 are the same rotation.
UNCHANGED = 1e-12


def one_frame_turns(quaternions: np.ndarray) -> np.ndarray:
    """(T - 1, ...) degrees each rotation (T, ..., 4) turns by from one frame to the next."""
    return np.degrees(rotations.quaternion_angle_between(quaternions[1:], quaternions[:-1]))


def without_new_snaps(
    filled: np.ndarray, base: np.ndarray, known: np.ndarray, skeleton: Skeleton, curves: np.ndarray | None = None
) -> np.ndarray:
    """``filled`` (T, J, 4) local quaternions, with each joint's rotations in a gap between its keys (``known``
    (T, J)) where its bone turns by more than SNAP_DEGREES in a frame, more than the even turn between the
    gap's keys turns it per frame and, where the base in that gap is the take's ``curves`` (T, J, 4; where
    given), more than they turn it there, its world rotation slerped back towards ``base``'s (T, J, 4; equal
    to ``filled`` at the keys), then from there towards the even turn, by the first of SHARES_TRIED that turns
    it no more than that; beyond the outermost keys, towards ``base``'s, within the base's largest turn there."""
    base_world = forward_kinematics_quaternion(base, np.zeros((len(base), 3)), skeleton)[0]
    base_turns = one_frame_turns(base_world)
    curve_turns = None
    if curves is not None:
        curve_turns = one_frame_turns(forward_kinematics_quaternion(curves, np.zeros((len(curves), 3)), skeleton)[0])
    result = filled.copy()
    world = np.empty_like(filled)
    unturned = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(filled), 4))  # above the root
    for joint in range(skeleton.num_joints):
        parent = skeleton.parents[joint]
        parent_world = world[:, parent] if parent >= 0 else unturned
        in_world = rotations.quaternion_multiply(parent_world, result[:, joint])
        turns = one_frame_turns(in_world)
        # a step from frame t to t + 1 lies in gap g, after the joint's g-th key (g: its keys at or before t)
        keys = np.flatnonzero(known[:, joint])
        step_gaps = np.cumsum(known[:, joint])[:-1]
        for gap in np.unique(step_gaps[turns > SNAP_DEGREES]):
            steps = step_gaps == gap
            frames = np.flatnonzero(np.append(steps, False) | np.insert(steps, 0, False))
            frames = frames[~known[frames, joint]]
            if not len(frames):
                continue  # a turn from one key to the next: the keys' own
            snapping, towards_base = in_world[frames], base_world[frames, joint]
            if np.abs((snapping * towards_base).sum(-1)).min() > 1.0 - UNCHANGED:
                continue  # the base's own turns: the take's curves, left as they are where the fill keeps them
            between_keys = 0 < gap < len(keys)
            if between_keys:
                first, last = keys[gap - 1], keys[gap]
                even_turn = one_frame_turns(in_world[[first, last]])[0] / (last - first)
                allowed = max(SNAP_DEGREES, float(even_turn) + ROUNDING_DEGREES)
                if curve_turns is not None and np.array_equal(base[frames, joint], curves[frames, joint]):
                    allowed = max(allowed, float(curve_turns[steps, joint].max()) + ROUNDING_DEGREES)
            else:
                allowed = max(SNAP_DEGREES, float(base_turns[steps, joint].max()))
            if turns[steps].max() <= allowed:
                continue
            tries = [rotations.quaternion_slerp(towards_base, snapping, share) for share in SHARES_TRIED]
            if between_keys:
                even = rotations.quaternion_slerp(in_world[first], in_world[last], (frames - first) / (last - first))
                tries += [rotations.quaternion_slerp(even, towards_base, share) for share in SHARES_TRIED]
            for rotation in tries:  # the last one always fits
                in_world[frames] = rotation
                if one_frame_turns(in_world)[steps].max() <= allowed:
                    break
            parent_inverse = rotations.quaternion_invert(parent_world[frames])
            result[frames, joint] = rotations.quaternion_multiply(parent_inverse, in_world[frames])
        world[:, joint] = in_world
    return result
