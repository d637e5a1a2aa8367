"""The canonical frame every window is put in before a model sees it.

docs/benchmark.md section 1: the root's mean x and z over the window are moved to
the origin, then the window is turned about the vertical (Y) axis so that the
root faces +X at a reference frame, where "facing" is the root's local +Y axis
in world space projected onto the XZ plane. The transform is rigid, so it is
undone exactly after the model has filled the window.
"""

from __future__ import annotations

import numpy as np

from . import rotations

# LAFAN1 in-betweening: the first CONTEXT_FRAMES frames of a window are known (then the transition, then the
# target), and the window is faced at the last of them; models are trained so, and every window is framed so
CONTEXT_FRAMES = 10
REFERENCE_FRAME = CONTEXT_FRAMES - 1
UP_AXIS = np.array([0.0, 1.0, 0.0])
FACING_AXIS = np.array([0.0, 1.0, 0.0])  # the root's local +Y, as docs/benchmark.md defines facing


def facing_yaw(root_quaternions: np.ndarray) -> np.ndarray:
    """Root quaternions (..., 4) -> yaw (...,) that turns their facing onto +X."""
    facing = rotations.quaternion_apply(
        root_quaternions, np.broadcast_to(FACING_AXIS, root_quaternions.shape[:-1] + (3,))
    )
    return np.arctan2(facing[..., 2], facing[..., 0])


def yaw_quaternion(yaw: np.ndarray) -> np.ndarray:
    """Rotation by ``yaw`` (...,) about +Y, as quaternions (..., 4)."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, np.sin(half), zero], axis=-1)


def canonical_transform(
    root_positions: np.ndarray, root_quaternions: np.ndarray, reference_frame: int | np.ndarray, centre_frames=None
) -> tuple[np.ndarray, np.ndarray]:
    """The (offset (..., 3), yaw quaternion (..., 4)) that put a window in the canonical frame.

    root_positions (..., T, 3) and root_quaternions (..., T, 4); the centre is the
    mean root x and z over ``centre_frames`` (a (..., T) bool mask; all frames when
    None), the facing is taken at ``reference_frame`` (an int or a (...,) array).
    """
    if centre_frames is None:
        centre = root_positions.mean(axis=-2)
    else:
        weights = np.asarray(centre_frames, dtype=np.float64)[..., None]
        centre = (root_positions * weights).sum(-2) / np.maximum(weights.sum(-2), 1.0)
    offset = np.stack([-centre[..., 0], np.zeros_like(centre[..., 0]), -centre[..., 2]], axis=-1)
    reference = np.asarray(reference_frame)
    reference_quaternion = np.take_along_axis(
        root_quaternions, np.broadcast_to(reference, root_quaternions.shape[:-2])[..., None, None], axis=-2
    )[..., 0, :]
    # a turn about +Y by atan2(z, x) takes the direction (x, 0, z) onto +X
    turn = yaw_quaternion(facing_yaw(reference_quaternion))
    return offset, turn


def apply_transform(
    root_positions: np.ndarray, root_quaternions: np.ndarray, offset: np.ndarray, turn: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Moves by ``offset`` then turns by ``turn`` about the origin's Y axis."""
    turn_per_frame = turn[..., None, :]
    positions = rotations.quaternion_apply(
        np.broadcast_to(turn_per_frame, root_positions.shape[:-1] + (4,)), root_positions + offset[..., None, :]
    )
    quaternions = rotations.quaternion_multiply(turn_per_frame, root_quaternions)
    return positions, quaternions


def undo_transform(
    root_positions: np.ndarray, root_quaternions: np.ndarray, offset: np.ndarray, turn: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    inverse_turn = rotations.quaternion_invert(turn)[..., None, :]
    positions = rotations.quaternion_apply(
        np.broadcast_to(inverse_turn, root_positions.shape[:-1] + (4,)), root_positions
    )
    quaternions = rotations.quaternion_multiply(inverse_turn, root_quaternions)
    return positions - offset[..., None, :], quaternions
