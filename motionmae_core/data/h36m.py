"""Human3.6M in its exponential-map release (Martinez et al. 2017): files, skeleton and conversion to Motion.

Each file ``S<k>/<action>_<subaction>.txt`` holds one 50 Hz frame per line,
99 comma-separated values: 3 root translation values, then the exponential
map of each of the 32 joints (joint 0 is the root).

Two conventions of the published forward kinematics (``fkl`` and
``revert_coordinate_space`` in Martinez et al.'s code, after Jain et al.'s
exp2xyz.m and revertCoordinateSpace.m) matter here:

- Rotations act on row vectors: a joint sits at ``offset @ R_parent +
  position_parent`` and turns with ``R_local @ R_parent``, where ``R`` is
  Rodrigues' formula on the exponential map ``r``. In the column-vector
  convention of :mod:`motionmae_core.motion.skeleton` the same rotation is ``R.T``,
  the exponential map ``-r``.
- The root's six values are not its global pose but its change since the
  previous frame, expressed in that frame's root coordinates (before the
  first frame the root is at the origin with the identity orientation). In the data a walk moves
  metres while these columns never exceed a few centimetres. The root is
  integrated here the way ``revert_coordinate_space`` does it.

Positions are in millimetres, in the frame of the first frame's root; the
published code only swaps the y and z columns for plotting, which is left out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion import rotations
from ..motion.skeleton import Motion, Skeleton

FRAME_RATE_HZ = 50
VALUES_PER_FRAME = 99
_IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])

# the 32-joint skeleton of the exponential-map release (../shared/data/h3.6m/skeleton.json); the names are the
# ones the published data loaders list (e.g. Mao et al. 2020), each end "Site" named after its parent to be unique
JOINT_NAMES = (
    "Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeBase_Site",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_Site",
    "Spine", "Spine1", "Neck", "Head", "Head_Site",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb", "LeftHandThumb_Site",
    "L_Wrist_End", "L_Wrist_End_Site",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb", "RightHandThumb_Site",
    "R_Wrist_End", "R_Wrist_End_Site",
)  # fmt: skip
PARENTS = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30,
)  # fmt: skip
OFFSETS_MM = (
    (0.0, 0.0, 0.0), (-132.948591, 0.0, 0.0), (0.0, -442.894612, 0.0), (0.0, -454.206447, 0.0),
    (0.0, 0.0, 162.767078), (0.0, 0.0, 74.999437), (132.948826, 0.0, 0.0), (0.0, -442.894413, 0.0),
    (0.0, -454.20659, 0.0), (0.0, 0.0, 162.767426), (0.0, 0.0, 74.999948), (0.0, 0.1, 0.0),
    (0.0, 233.383263, 0.0), (0.0, 257.077681, 0.0), (0.0, 121.134938, 0.0), (0.0, 115.002227, 0.0),
    (0.0, 257.077681, 0.0), (0.0, 151.034226, 0.0), (0.0, 278.882773, 0.0), (0.0, 251.733451, 0.0),
    (0.0, 0.0, 0.0), (0.0, 0.0, 99.999627), (0.0, 100.000188, 0.0), (0.0, 0.0, 0.0),
    (0.0, 257.077681, 0.0), (0.0, 151.031437, 0.0), (0.0, 278.892924, 0.0), (0.0, 251.72868, 0.0),
    (0.0, 0.0, 0.0), (0.0, 0.0, 99.999888), (0.0, 137.499922, 0.0), (0.0, 0.0, 0.0),
)  # fmt: skip

# Mao et al. 2020 evaluate MPJPE on 22 joints: all but 0, 1, 6, 11, 16, 20, 23, 24, 28, 31
MPJPE_JOINTS = (2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26, 27, 29, 30)

ACTIONS = (
    "walking", "eating", "smoking", "discussion", "directions", "greeting", "phoning", "posing",
    "purchases", "sitting", "sittingdown", "takingphoto", "waiting", "walkingdog", "walkingtogether",
)  # fmt: skip
SUBACTIONS = (1, 2)


def h36m_skeleton() -> Skeleton:
    """The 32-joint Human3.6M skeleton, offsets in millimetres."""
    return Skeleton(JOINT_NAMES, np.array(PARENTS), np.array(OFFSETS_MM))


def read_h36m_sequence(path: str | Path) -> np.ndarray:
    """One file of the exponential-map release -> (T, 99) float64 at 50 Hz."""
    try:
        sequence = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as error:
        raise ValueError(f"{path}: not a Human3.6M exponential-map file: {error}") from None
    if sequence.shape[1] != VALUES_PER_FRAME:
        raise ValueError(f"{path}: expected {VALUES_PER_FRAME} values per line, found {sequence.shape[1]}")
    return sequence


def integrate_root(sequence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root deltas of a (T, 99) sequence -> global root quaternions (T, 4) and positions (T, 3).

    Per frame, in column-vector form: ``position_t = position_{t-1} + R_{t-1} v_t``
    and ``R_t = R_{t-1} exp(-r_t)``, starting from the identity at the origin
    (``revert_coordinate_space`` with ``R0 = I, T0 = 0``).
    """
    orientations = _cumulative_product(rotations.axis_angle_to_quaternion(-sequence[:, 3:6]))
    previous_orientations = np.concatenate([[_IDENTITY_QUATERNION], orientations[:-1]])
    positions = np.cumsum(rotations.quaternion_apply(previous_orientations, sequence[:, :3]), axis=0)
    return orientations, positions


def _cumulative_product(quaternions: np.ndarray) -> np.ndarray:
    """q_0, q_0 q_1, q_0 q_1 q_2, ... along axis 0, as a prefix scan with doubling
    steps: log2(T) vectorised products instead of a Python loop over frames."""
    products = quaternions.copy()
    step = 1
    while step < len(products):
        products[step:] = rotations.quaternion_multiply(products[:-step], products[step:])
        step *= 2
    return products


def h36m_sequence_to_motion(sequence: np.ndarray, frame_time: float = 1.0 / FRAME_RATE_HZ, name: str = "") -> Motion:
    """(T, 99) exponential-map frames -> Motion on :func:`h36m_skeleton`.

    Its global positions are those of the published forward kinematics
    (``revert_coordinate_space`` then ``fkl``), without the plotting y/z swap.
    ``frame_time`` is 0.04 for a sequence at 25 Hz (every other frame).
    """
    skeleton = h36m_skeleton()
    local_quaternions = rotations.axis_angle_to_quaternion(-sequence[:, 3:].reshape(-1, skeleton.num_joints, 3))
    root_quaternions, root_positions = integrate_root(sequence)
    local_quaternions[:, 0] = root_quaternions
    local_quaternions = rotations.remove_quaternion_sign_flips(rotations.standardize_quaternion(local_quaternions))
    return Motion(skeleton, skeleton.offsets[0] + root_positions, local_quaternions, frame_time, name)
