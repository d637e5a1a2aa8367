"""Rotation conversions in torch, batched over leading dimensions.

Conventions shared with :mod:`motionmae_core.motion.rotations` (same names,
same results):

- quaternions are ``(..., 4)`` arrays ``(w, x, y, z)``, as in Blender;
- rotation matrices are ``(..., 3, 3)`` and act on column vectors;
- the continuous 6D form (Zhou et al. 2019) is the first two *columns* of
  the matrix, concatenated: ``(..., 6)``;
- Euler angles are radians ``(..., 3)`` given in the order of ``order``
  (e.g. ``"ZXY"``), composed as intrinsic rotations, the BVH convention:
  ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``;
- axis-angle (the exponential map) is ``(..., 3)``: axis times angle.

Every function is differentiable where the rotation is.
"""

from __future__ import annotations

import torch

_EPS = 1e-8


def quaternion_to_matrix(quaternions: torch.Tensor) -> torch.Tensor:
    """Unit or non-unit quaternions (..., 4) -> rotation matrices (..., 3, 3)."""
    q = torch.as_tensor(quaternions)
    w, x, y, z = q.unbind(-1)
    two_s = 2.0 / ((q * q).sum(-1)).clamp_min(_EPS)
    matrix = torch.stack(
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
        dim=-1,
    )
    return matrix.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) with w >= 0.

    Each of the four standard formulas divides by one of 4w^2, 4x^2, 4y^2,
    4z^2; picking the largest keeps the division well conditioned.
    """
    m = torch.as_tensor(matrix)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    four_squares = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        dim=-1,
    )
    candidates = torch.stack(
        [
            torch.stack([four_squares[..., 0], m21 - m12, m02 - m20, m10 - m01], dim=-1),
            torch.stack([m21 - m12, four_squares[..., 1], m10 + m01, m02 + m20], dim=-1),
            torch.stack([m02 - m20, m10 + m01, four_squares[..., 2], m12 + m21], dim=-1),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, four_squares[..., 3]], dim=-1),
        ],
        dim=-2,
    )
    best = four_squares.argmax(-1)
    chosen = torch.take_along_dim(candidates, best[..., None, None], dim=-2)[..., 0, :]
    chosen = chosen / (2.0 * torch.sqrt((torch.take_along_dim(four_squares, best[..., None], -1)).clamp_min(_EPS)))
    return standardize_quaternion(normalize_quaternion(chosen))


def normalize_quaternion(quaternions: torch.Tensor) -> torch.Tensor:
    q = torch.as_tensor(quaternions)
    return q / (torch.linalg.norm(q, dim=-1, keepdim=True)).clamp_min(_EPS)


def standardize_quaternion(quaternions: torch.Tensor) -> torch.Tensor:
    """Picks the representative with a non-negative real part."""
    q = torch.as_tensor(quaternions)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = torch.as_tensor(a).unbind(-1)
    bw, bx, by, bz = torch.as_tensor(b).unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quaternion_invert(quaternions: torch.Tensor) -> torch.Tensor:
    """Inverse of unit quaternions (the conjugate)."""
    q = torch.as_tensor(quaternions)
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quaternion_angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) and (..., 4) -> (...) the angle in radians of the turn from one to the other."""
    return 2.0 * torch.arccos((a * b).sum(-1).abs().clamp(0.0, 1.0))


def quaternion_apply(quaternions: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Rotates points (..., 3) by unit quaternions (..., 4)."""
    q = torch.as_tensor(quaternions)
    p = torch.as_tensor(points)
    vector = q[..., 1:]
    uv = torch.linalg.cross(vector, p)
    return p + 2.0 * (q[..., :1] * uv + torch.linalg.cross(vector, uv))


def matrix_to_rotation_6d(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> 6D: first two columns, (..., 6)."""
    m = torch.as_tensor(matrix)
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def rotation_6d_to_matrix(rotation_6d: torch.Tensor) -> torch.Tensor:
    """6D (..., 6) -> rotation matrices (..., 3, 3) by Gram-Schmidt."""
    d6 = torch.as_tensor(rotation_6d)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / (torch.linalg.norm(a1, dim=-1, keepdim=True)).clamp_min(_EPS)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / (torch.linalg.norm(b2, dim=-1, keepdim=True)).clamp_min(_EPS)
    b3 = torch.linalg.cross(b1, b2)
    return torch.stack([b1, b2, b3], dim=-1)


def quaternion_to_rotation_6d(quaternions: torch.Tensor) -> torch.Tensor:
    return matrix_to_rotation_6d(quaternion_to_matrix(quaternions))


def rotation_6d_to_quaternion(rotation_6d: torch.Tensor) -> torch.Tensor:
    return matrix_to_quaternion(rotation_6d_to_matrix(rotation_6d))


def _axis_rotation_matrix(axis: str, angle: torch.Tensor) -> torch.Tensor:
    cos, sin = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, cos, -sin, zero, sin, cos)
    elif axis == "Y":
        rows = (cos, zero, sin, zero, one, zero, -sin, zero, cos)
    elif axis == "Z":
        rows = (cos, -sin, zero, sin, cos, zero, zero, zero, one)
    else:
        raise ValueError(f"unknown rotation axis {axis!r}")
    return torch.stack(rows, dim=-1).reshape(angle.shape + (3, 3))


def _check_order(order: str) -> str:
    order = order.upper()
    if len(order) != 3 or set(order) - set("XYZ") or order[0] == order[1] or order[1] == order[2]:
        raise ValueError(f"invalid Euler order {order!r}")
    return order


def euler_angles_to_matrix(euler_angles: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles (..., 3), radians, in ``order`` -> matrices."""
    angles = torch.as_tensor(euler_angles)
    order = _check_order(order)
    r0, r1, r2 = (_axis_rotation_matrix(axis, angles[..., i]) for i, axis in enumerate(order))
    return r0 @ r1 @ r2


def _angle_from_tait_bryan(axis: str, other_axis: str, data: torch.Tensor, horizontal: bool, tait_bryan: bool):
    """One outer angle from a row or column of the matrix (see PyTorch3D's derivation)."""
    i1, i2 = {"X": (2, 1), "Y": (0, 2), "Z": (1, 0)}[axis]
    if horizontal:
        i2, i1 = i1, i2
    even = (axis + other_axis) in ["XY", "YZ", "ZX"]
    if horizontal == even:
        return torch.atan2(data[..., i1], data[..., i2])
    if tait_bryan:
        return torch.atan2(-data[..., i2], data[..., i1])
    return torch.atan2(data[..., i2], -data[..., i1])


def matrix_to_euler_angles(matrix: torch.Tensor, order: str) -> torch.Tensor:
    """Rotation matrices -> intrinsic Euler angles (..., 3) in ``order``.

    The middle angle lies in [-pi/2, pi/2] (Tait-Bryan orders) or [0, pi]
    (proper Euler orders such as ``"ZXZ"``).
    """
    m = torch.as_tensor(matrix)
    order = _check_order(order)
    index = {"X": 0, "Y": 1, "Z": 2}
    i0, i2 = index[order[0]], index[order[2]]
    tait_bryan = i0 != i2
    if tait_bryan:
        sign = -1.0 if (i0 - i2) in (-1, 2) else 1.0
        central = torch.asin(torch.clamp(m[..., i0, i2] * sign, -1.0, 1.0))
    else:
        central = torch.acos(torch.clamp(m[..., i0, i0], -1.0, 1.0))
    first = _angle_from_tait_bryan(order[0], order[1], m[..., i2], False, tait_bryan)
    last = _angle_from_tait_bryan(order[2], order[1], m[..., i0, :], True, tait_bryan)
    return torch.stack([first, central, last], dim=-1)


def euler_angles_to_quaternion(euler_angles: torch.Tensor, order: str) -> torch.Tensor:
    return matrix_to_quaternion(euler_angles_to_matrix(euler_angles, order))


def quaternion_to_euler_angles(quaternions: torch.Tensor, order: str) -> torch.Tensor:
    return matrix_to_euler_angles(quaternion_to_matrix(quaternions), order)


def axis_angle_to_quaternion(axis_angle: torch.Tensor) -> torch.Tensor:
    """Axis-angle / exponential map (..., 3) -> unit quaternions (..., 4)."""
    v = torch.as_tensor(axis_angle)
    angle = torch.linalg.norm(v, dim=-1, keepdim=True)
    half = 0.5 * angle
    small = angle < 1e-6
    # sin(a/2)/a, with its Taylor series near zero where the ratio is 0/0
    sin_half_over_angle = torch.where(
        small, 0.5 - angle * angle / 48.0, torch.sin(half) / torch.where(small, 1.0, angle)
    )
    return torch.cat([torch.cos(half), v * sin_half_over_angle], dim=-1)


def quaternion_to_axis_angle(quaternions: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) -> axis-angle (..., 3) with angle in [0, pi]."""
    q = standardize_quaternion(normalize_quaternion(quaternions))
    norm = torch.linalg.norm(q[..., 1:], dim=-1, keepdim=True)
    half = torch.atan2(norm, q[..., :1])
    angle = 2.0 * half
    small = norm < 1e-6
    angle_over_sin_half = torch.where(small, 2.0 + angle * angle / 12.0, angle / torch.where(small, 1.0, norm))
    return q[..., 1:] * angle_over_sin_half


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    return quaternion_to_matrix(axis_angle_to_quaternion(axis_angle))


def matrix_to_axis_angle(matrix: torch.Tensor) -> torch.Tensor:
    return quaternion_to_axis_angle(matrix_to_quaternion(matrix))


def quaternion_slerp(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Spherical linear interpolation along the shorter arc.

    ``t`` broadcasts against the quaternions without their last axis, so
    ``q0, q1`` of shape (J, 4) with ``t`` of shape (T, 1) give (T, J, 4).
    """
    q0 = normalize_quaternion(q0)
    q1 = normalize_quaternion(q1)
    t = torch.as_tensor(t, dtype=q0.dtype, device=q0.device)[..., None]
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = torch.abs(dot)
    # nearly parallel: the sine ratio is 0/0, linear interpolation is exact to first order
    linear = dot > 1.0 - 1e-6
    theta = torch.acos(torch.clamp(dot, -1.0, 1.0))
    sin_theta = torch.where(linear, 1.0, torch.sin(theta))
    w0 = torch.where(linear, 1.0 - t, torch.sin((1.0 - t) * theta) / sin_theta)
    w1 = torch.where(linear, t, torch.sin(t * theta) / sin_theta)
    return normalize_quaternion(w0 * q0 + w1 * q1)


def remove_quaternion_sign_flips(quaternions: torch.Tensor) -> torch.Tensor:
    """Along axis 0 (time), negates q_t wherever -q_t is closer to q_{t-1}.

    Flipping never changes |q_t . q_{t-1}|, so the sign of frame t is the
    product of the signs of the dot products up to t.
    """
    q = torch.as_tensor(quaternions)
    if q.shape[0] < 2:
        return q.clone()
    dots = (q[1:] * q[:-1]).sum(-1)
    signs = torch.cumprod(torch.where(dots < 0, -1.0, 1.0), dim=0)
    signs = torch.cat([torch.ones_like(signs[:1]), signs], dim=0)
    return q * signs[..., None].to(q.dtype)
