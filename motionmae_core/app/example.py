"""The built-in example: a short piece of blocking keyed by the project itself.

Starting from the model's neutral pose (the mean pose of its training data),
a right arm is raised to wave and lowered again while the character steps
forward: five keyed poses in 72 frames, the kind of blocking an animator
would hand to Fill Gaps. No mocap file is involved.
"""

from __future__ import annotations

import numpy as np

from ..motion import rotations
from ..motion.skeleton import Motion, Skeleton, forward_kinematics

KEY_FRAMES = (0, 18, 36, 54, 71)
FRAME_TIME = 1 / 30


def _turn_joint(local_rotations: np.ndarray, skeleton: Skeleton, joint: int, axis: np.ndarray, angle: float):
    """Turns ``joint`` (and everything below it) by ``angle`` about a world ``axis``."""
    global_rotations, _ = forward_kinematics(local_rotations[None], np.zeros((1, 3)), skeleton)
    parent = global_rotations[0, skeleton.parents[joint]]
    turn = rotations.axis_angle_to_matrix(axis / np.linalg.norm(axis) * angle)
    local_rotations[joint] = parent.T @ turn @ parent @ local_rotations[joint]


def _joint_height(local_rotations, skeleton, joint) -> float:
    return forward_kinematics(local_rotations[None], np.zeros((1, 3)), skeleton)[1][0, joint, 1]


def _raised(neutral, skeleton, shoulder, elbow, hand, forward, arm_angle, elbow_angle):
    pose = neutral.copy()
    # the sign that lifts the hand, whatever way the rig's axes point
    for joint, angle in ((shoulder, arm_angle), (elbow, elbow_angle)):
        trials = []
        for sign in (1.0, -1.0):
            trial = pose.copy()
            _turn_joint(trial, skeleton, joint, forward, sign * angle)
            trials.append((_joint_height(trial, skeleton, hand), trial))
        pose = max(trials, key=lambda item: item[0])[1]
    return pose


def example_motion(skeleton: Skeleton, neutral_rotations: np.ndarray, root_height: float) -> tuple[Motion, np.ndarray]:
    """(motion, known frames (T,)) on ``skeleton``; ``neutral_rotations`` (J, 3, 3) are local."""
    names = [name.lower() for name in skeleton.names]

    def find(*words):
        for index, name in enumerate(names):
            if all(word in name for word in words):
                return index
        raise ValueError(f"the model's skeleton has no joint named like {' '.join(words)}")

    upper_arm, lower_arm, hand = find("upperarm", "_r"), find("lowerarm", "_r"), find("hand", "_r")
    _, neutral_positions = forward_kinematics(neutral_rotations[None], np.zeros((1, 3)), skeleton)
    toes = neutral_positions[0, find("toes", "_l")] - neutral_positions[0, find("foot", "_l")]
    forward = np.array([toes[0], 0.0, toes[2]])
    forward /= np.linalg.norm(forward)

    raised = _raised(neutral_rotations, skeleton, upper_arm, lower_arm, hand, forward, np.radians(140), 0.0)
    wave_in = _raised(neutral_rotations, skeleton, upper_arm, lower_arm, hand, forward, np.radians(140), np.radians(40))
    poses = [neutral_rotations, raised, wave_in, raised, neutral_rotations]
    step = 40.0  # cm forward over the take
    roots = [np.array([0.0, root_height, 0.0]) + forward * step * frame / KEY_FRAMES[-1] for frame in KEY_FRAMES]

    num_frames = KEY_FRAMES[-1] + 1
    local_quaternions = np.tile(rotations.matrix_to_quaternion(neutral_rotations), (num_frames, 1, 1))
    root_positions = np.tile(roots[0], (num_frames, 1))
    for frame, pose, root in zip(KEY_FRAMES, poses, roots, strict=True):
        local_quaternions[frame] = rotations.matrix_to_quaternion(pose)
        root_positions[frame] = root
    known = np.zeros(num_frames, dtype=bool)
    known[list(KEY_FRAMES)] = True
    return Motion(skeleton, root_positions, local_quaternions, FRAME_TIME, "example_wave"), known
