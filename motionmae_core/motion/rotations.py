"""Rotation conversions in numpy, batched over leading dimensions.

Conventions shared with :mod:`motionmae_core.model.rotations_torch` (same names,
same results):

- quaternions are ``(..., 4)`` arrays ``(w, x, y, z)``, as in Blender;
- rotation matrices are ``(..., 3, 3)`` and act on column vectors;
- the continuous 6D form (Zhou et al. 2019) is the first two *columns* of
  the matrix, concatenated: ``(..., 6)``;
- Euler angles are radians ``(..., 3)`` given in the order of ``order``
  (e.g. ``"ZXY"``), composed as intrinsic rotations, the BVH convention:
  ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``;
- axis-angle (the exponential map) is ``(..., 3)``: axis times angle.

This module is imported inside Blender, so it must not import torch.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-8


def quaternion_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """Unit or non-unit quaternions (..., 4) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(quaternions)
    w, x, y, z = np.moveaxis(q, -1, 0)
    two_s = 2.0 / np.maximum((q * q).sum(-1), _EPS)
    matrix = np.stack(
        [
            1 - two_s * (y * y + z * z),
            two_s * (x * y - z * w),
            two_s * (x * z + y * w),
            two_s * (x * y + z * w),
            1 - two_s * (x * x + z * z),
            two_s * (y * z - x * w),
            two_s * (x * z - y * w),
            two_s * (y * z + x * w),
            1 - two_s * (x * x + y * y),
        ],
        axis=-1,
    )
    return matrix.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) with w >= 0.

    Each of the four standard formulas divides by one of 4w^2, 4x^2, 4y^2,
    4z^2; picking the largest keeps the division well conditioned.
    """
    m = np.asarray(matrix)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    four_squares = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1,
    )
    candidates = np.stack(
        [
            np.stack([four_squares[..., 0], m21 - m12, m02 - m20, m10 - m01], axis=-1),
            np.stack([m21 - m12, four_squares[..., 1], m10 + m01, m02 + m20], axis=-1),
            np.stack([m02 - m20, m10 + m01, four_squares[..., 2], m12 + m21], axis=-1),
            np.stack([m10 - m01, m20 + m02, m21 + m12, four_squares[..., 3]], axis=-1),
        ],
        axis=-2,
    )
    best = four_squares.argmax(-1)
    chosen = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    chosen = chosen / (2.0 * np.sqrt(np.maximum(np.take_along_axis(four_squares, best[..., None], -1), _EPS)))
    return standardize_quaternion(normalize_quaternion(chosen))


def normalize_quaternion(quaternions: np.ndarray) -> np.ndarray:
    q = np.asarray(quaternions)
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def standardize_quaternion(quaternions: np.ndarray) -> np.ndarray:
    """Picks the representative with a non-negative real part."""
    q = np.asarray(quaternions)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quaternion_invert(quaternions: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions (the conjugate)."""
    q = np.asarray(quaternions)
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quaternion_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) and (..., 4) -> (...) the angle in radians of the turn from one to the other."""
    return 2.0 * np.arccos(np.clip(np.abs((a * b).sum(-1)), 0.0, 1.0))


def quaternion_apply(quaternions: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rotates points (..., 3) by unit quaternions (..., 4)."""
    q = np.asarray(quaternions)
    p = np.asarray(points)
    vector = q[..., 1:]
    uv = np.cross(vector, p)
    return p + 2.0 * (q[..., :1] * uv + np.cross(vector, uv))


def matrix_to_rotation_6d(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> 6D: first two columns, (..., 6)."""
    m = np.asarray(matrix)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rotation_6d_to_matrix(rotation_6d: np.ndarray) -> np.ndarray:
    """6D (..., 6) -> rotation matrices (..., 3, 3) by Gram-Schmidt."""
    d6 = np.asarray(rotation_6d)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), _EPS)
    b2 = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
    b2 = b2 / np.maximum(np.linalg.norm(b2, axis=-1, keepdims=True), _EPS)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def quaternion_to_rotation_6d(quaternions: np.ndarray) -> np.ndarray:
    return matrix_to_rotation_6d(quaternion_to_matrix(quaternions))


def rotation_6d_to_quaternion(rotation_6d: np.ndarray) -> np.ndarray:
    return matrix_to_quaternion(rotation_6d_to_matrix(rotation_6d))


def _axis_rotation_matrix(axis: str, angle: np.ndarray) -> np.ndarray:
    cos, sin = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, cos, -sin, zero, sin, cos)
    elif axis == "Y":
        rows = (cos, zero, sin, zero, one, zero, -sin, zero, cos)
    elif axis == "Z":
        rows = (cos, -sin, zero, sin, cos, zero, zero, zero, one)
    else:
        raise ValueError(f"unknown rotation axis {axis!r}")
    return np.stack(rows, axis=-1).reshape(angle.shape + (3, 3))


def _check_order(order: str) -> str:
    order = order.upper()
    if len(order) != 3 or set(order) - set("XYZ") or order[0] == order[1] or order[1] == order[2]:
        raise ValueError(f"invalid Euler order {order!r}")
    return order


def euler_angles_to_matrix(euler_angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (..., 3), radians, in ``order`` -> matrices."""
    angles = np.asarray(euler_angles)
    order = _check_order(order)
    r0, r1, r2 = (_axis_rotation_matrix(axis, angles[..., i]) for i, axis in enumerate(order))
    return r0 @ r1 @ r2


def _angle_from_tait_bryan(axis: str, other_axis: str, data: np.ndarray, horizontal: bool, tait_bryan: bool):
    """One outer angle from a row or column of the matrix (see PyTorch3D's derivation)."""
    i1, i2 = {"X": (2, 1), "Y": (0, 2), "Z": (1, 0)}[axis]
    if horizontal:
        i2, i1 = i1, i2
    even = (axis + other_axis) in ["XY", "YZ", "ZX"]
    if horizontal == even:
        return np.arctan2(data[..., i1], data[..., i2])
    if tait_bryan:
        return np.arctan2(-data[..., i2], data[..., i1])
    return np.arctan2(data[..., i2], -data[..., i1])


def matrix_to_euler_angles(matrix: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrices -> intrinsic Euler angles (..., 3) in ``order``.

    The middle angle lies in [-pi/2, pi/2] (Tait-Bryan orders) or [0, pi]
    (proper Euler orders such as ``"ZXZ"``).
    """
    m = np.asarray(matrix)
    order = _check_order(order)
    index = {"X": 0, "Y": 1, "Z": 2}
    i0, i2 = index[order[0]], index[order[2]]
    tait_bryan = i0 != i2
    if tait_bryan:
        sign = -1.0 if (i0 - i2) in (-1, 2) else 1.0
        central = np.arcsin(np.clip(m[..., i0, i2] * sign, -1.0, 1.0))
    else:
        central = np.arccos(np.clip(m[..., i0, i0], -1.0, 1.0))
    first = _angle_from_tait_bryan(order[0], order[1], m[..., i2], False, tait_bryan)
    last = _angle_from_tait_bryan(order[2], order[1], m[..., i0, :], True, tait_bryan)
    return np.stack([first, central, last], axis=-1)


def euler_angles_to_quaternion(euler_angles: np.ndarray, order: str) -> np.ndarray:
    return matrix_to_quaternion(euler_angles_to_matrix(euler_angles, order))


def quaternion_to_euler_angles(quaternions: np.ndarray, order: str) -> np.ndarray:
    return matrix_to_euler_angles(quaternion_to_matrix(quaternions), order)


def axis_angle_to_quaternion(axis_angle: np.ndarray) -> np.ndarray:
    """Axis-angle / exponential map (..., 3) -> unit quaternions (..., 4)."""
    v = np.asarray(axis_angle)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-6
    # sin(a/2)/a, with its Taylor series near zero where the ratio is 0/0
    sin_half_over_angle = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half), v * sin_half_over_angle], axis=-1)


def quaternion_to_axis_angle(quaternions: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> axis-angle (..., 3) with angle in [0, pi]."""
    q = standardize_quaternion(normalize_quaternion(quaternions))
    norm = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    half = np.arctan2(norm, q[..., :1])
    angle = 2.0 * half
    small = norm < 1e-6
    angle_over_sin_half = np.where(small, 2.0 + angle * angle / 12.0, angle / np.where(small, 1.0, norm))
    return q[..., 1:] * angle_over_sin_half


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    return quaternion_to_matrix(axis_angle_to_quaternion(axis_angle))


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    return quaternion_to_axis_angle(matrix_to_quaternion(matrix))


def quaternion_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    ``t`` broadcasts against the quaternions without their last axis, so
    ``q0, q1`` of shape (J, 4) with ``t`` of shape (T, 1) give (T, J, 4).
    """
    q0 = normalize_quaternion(q0)
    q1 = normalize_quaternion(q1)
    t = np.asarray(t, dtype=q0.dtype)[..., None]
    dot = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    # nearly parallel: the sine ratio is 0/0, linear interpolation is exact to first order
    linear = dot > 1.0 - 1e-6
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.where(linear, 1.0, np.sin(theta))
    w0 = np.where(linear, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    w1 = np.where(linear, t, np.sin(t * theta) / sin_theta)
    return normalize_quaternion(w0 * q0 + w1 * q1)


def remove_quaternion_sign_flips(quaternions: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """Along axis 0 (time), negates q_t wherever -q_t is closer to q_{t-1} (as corrected).

    Flipping never changes |q_t . q_{t-1}|, so the sign of frame t is the product of the signs of the dot
    products since the first frame, or since the last frame before it that ``keep`` (T, ...) marks: frames
    whose values stay as they are (an animator's keys), which the frames after them follow.
    """
    q = np.asarray(quaternions)
    if q.shape[0] < 2:
        return q.copy()
    flips = np.zeros(q.shape[:-1], dtype=np.int64)
    flips[1:] = (q[1:] * q[:-1]).sum(-1) < 0
    flips = np.cumsum(flips, axis=0)
    if keep is not None:
        frames = np.arange(len(q)).reshape(-1, *[1] * (q.ndim - 2))
        last_kept = np.maximum.accumulate(np.where(keep, frames, 0), axis=0)
        flips -= np.take_along_axis(flips, last_kept, axis=0)
    return np.where((flips % 2 == 1)[..., None], -q, q)
