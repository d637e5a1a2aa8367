"""A fill must not snap a bone round where the curves it replaces turn it smoothly.

A model far from its training data (an in-place run, say) can put the frame next to a key in a pose the key
is not near: the bone then turns 40-55 degrees in one frame, which an animator sees at once and no curve
through the same keys does. :func:`without_new_snaps` takes such a joint, in such a gap between its keys, back
towards the base it was weighed against (the take's curves, or the first guess) until it turns no more in a
frame than SNAP_DEGREES or the base's own largest turn in that gap. Turns are of the bones' world rotations,
as an animator sees them, and so is the way back (a foot's local rotation taken back alone still snaps with
its shin); the joints are taken from the root down, each on its parent's final rotations.
"""

from __future__ import annotations

import numpy as np

from . import rotations
from .skeleton import Skeleton, forward_kinematics_quaternion

# A one-frame turn larger than this (at the take's rate) is a snap unless the base turns so in the same gap.
SNAP_DEGREES = 30.0
# The shares of the model's rotation tried, in turn, where the whole of it snaps (0: the base's).
SHARES_TRIED = (0.75, 0.5, 0.25, 0.0)


def one_frame_turns(quaternions: np.ndarray) -> np.ndarray:
    """(T - 1, ...) degrees each rotation (T, ..., 4) turns by from one frame to the next."""
    dot = np.abs((quaternions[1:] * quaternions[:-1]).sum(-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def without_new_snaps(filled: np.ndarray, base: np.ndarray, known: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """``filled`` (T, J, 4) local quaternions, with each joint's rotations in a gap between its keys (``known``
    (T, J)) where its bone turns by more than SNAP_DEGREES in a frame, more than ``base`` (T, J, 4; equal to
    ``filled`` at the keys) turns it there, its world rotation slerped back towards ``base``'s by the first of
    SHARES_TRIED that turns it no more than that."""
    base_world = forward_kinematics_quaternion(base, np.zeros((len(base), 3)), skeleton)[0]
    base_turns = one_frame_turns(base_world)
    result = filled.copy()
    world = np.empty_like(filled)
    unturned = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(filled), 4))  # above the root
    for joint in range(skeleton.num_joints):
        parent = skeleton.parents[joint]
        parent_world = world[:, parent] if parent >= 0 else unturned
        in_world = rotations.quaternion_multiply(parent_world, result[:, joint])
        turns = one_frame_turns(in_world)
        # a step from frame t to t + 1 lies in the gap after the joint's last key at or before t
        step_gaps = np.cumsum(known[:, joint])[:-1]
        for gap in np.unique(step_gaps[turns > SNAP_DEGREES]):
            steps = step_gaps == gap
            allowed = max(SNAP_DEGREES, float(base_turns[steps, joint].max()))
            if turns[steps].max() <= allowed:
                continue
            frames = np.flatnonzero(np.append(steps, False) | np.insert(steps, 0, False))
            frames = frames[~known[frames, joint]]
            snapping = in_world[frames]
            for share in SHARES_TRIED:
                in_world[frames] = rotations.quaternion_slerp(base_world[frames, joint], snapping, share)
                if one_frame_turns(in_world)[steps].max() <= allowed:
                    break
            parent_inverse = rotations.quaternion_invert(parent_world[frames])
            result[frames, joint] = rotations.quaternion_multiply(parent_inverse, in_world[frames])
        world[:, joint] = in_world
    return result
