"""Round trips for every rotation conversion, and numpy/torch agreement."""

import numpy as np
import pytest
import torch

from motionmae_core.model import rotations_torch as RT
from motionmae_core.motion import rotations as R

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZXZ", "XYX"]


@pytest.fixture
def quaternions():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(64, 5, 4))
    return R.standardize_quaternion(R.normalize_quaternion(q))


def assert_same_rotation(q_a, q_b, atol=1e-6):
    np.testing.assert_allclose(np.abs((q_a * q_b).sum(-1)), 1.0, atol=atol)


def test_quaternion_matrix_round_trip(quaternions):
    np.testing.assert_allclose(R.matrix_to_quaternion(R.quaternion_to_matrix(quaternions)), quaternions, atol=1e-9)
    m = R.quaternion_to_matrix(quaternions)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-9)


def test_matrix_to_quaternion_near_half_turns():
    # 180-degree turns are where a naive trace formula divides by zero
    axes = np.eye(3)
    q = np.concatenate([np.zeros((3, 1)), axes], axis=-1)
    assert_same_rotation(R.matrix_to_quaternion(R.quaternion_to_matrix(q)), q)


def test_rotation_6d_round_trip(quaternions):
    m = R.quaternion_to_matrix(quaternions)
    np.testing.assert_allclose(R.rotation_6d_to_matrix(R.matrix_to_rotation_6d(m)), m, atol=1e-9)
    np.testing.assert_allclose(
        R.rotation_6d_to_quaternion(R.quaternion_to_rotation_6d(quaternions)), quaternions, atol=1e-9
    )


@pytest.mark.parametrize("order", ORDERS)
def test_euler_round_trip(quaternions, order):
    euler = R.quaternion_to_euler_angles(quaternions, order)
    assert_same_rotation(R.euler_angles_to_quaternion(euler, order), quaternions)


def test_euler_matches_composed_axis_rotations():
    angles = np.array([0.3, -0.7, 1.1])
    expected = (
        R.axis_angle_to_matrix(np.array([0, 0, 0.3]))
        @ R.axis_angle_to_matrix(np.array([-0.7, 0, 0]))
        @ R.axis_angle_to_matrix(np.array([0, 1.1, 0]))
    )
    np.testing.assert_allclose(R.euler_angles_to_matrix(angles, "ZXY"), expected, atol=1e-12)


def test_axis_angle_round_trip(quaternions):
    aa = R.quaternion_to_axis_angle(quaternions)
    assert np.all(np.linalg.norm(aa, axis=-1) <= np.pi + 1e-9)
    assert_same_rotation(R.axis_angle_to_quaternion(aa), quaternions)
    np.testing.assert_allclose(R.axis_angle_to_matrix(aa), R.quaternion_to_matrix(quaternions), atol=1e-9)
    np.testing.assert_allclose(R.matrix_to_axis_angle(R.axis_angle_to_matrix(aa)), aa, atol=1e-7)
    zero = np.zeros(3)
    np.testing.assert_allclose(R.axis_angle_to_quaternion(zero), [1, 0, 0, 0])
    np.testing.assert_allclose(R.quaternion_to_axis_angle(np.array([1.0, 0, 0, 0])), zero)


def test_quaternion_algebra(quaternions):
    a, b = quaternions[:, 0], quaternions[:, 1]
    np.testing.assert_allclose(
        R.quaternion_to_matrix(R.quaternion_multiply(a, b)),
        R.quaternion_to_matrix(a) @ R.quaternion_to_matrix(b),
        atol=1e-9,
    )
    identity = R.quaternion_multiply(a, R.quaternion_invert(a))
    np.testing.assert_allclose(identity, np.broadcast_to([1.0, 0, 0, 0], identity.shape), atol=1e-9)
    points = np.random.default_rng(1).normal(size=(64, 3))
    np.testing.assert_allclose(
        R.quaternion_apply(a, points), (R.quaternion_to_matrix(a) @ points[..., None])[..., 0], atol=1e-9
    )


def test_quaternion_angle_between_is_the_turn_whatever_the_signs(quaternions):
    """The angle of the axis-angle turn from one rotation to the other, the same for -q, in numpy and torch."""
    rng = np.random.default_rng(1)
    axis_angle = rng.normal(size=quaternions.shape[:-1] + (3,))
    turned = R.quaternion_multiply(quaternions, R.axis_angle_to_quaternion(axis_angle))
    angle = np.linalg.norm(R.quaternion_to_axis_angle(R.axis_angle_to_quaternion(axis_angle)), axis=-1)
    np.testing.assert_allclose(R.quaternion_angle_between(quaternions, turned), angle, atol=1e-6)
    np.testing.assert_allclose(R.quaternion_angle_between(quaternions, -turned), angle, atol=1e-6)
    torch_angle = RT.quaternion_angle_between(torch.from_numpy(quaternions), torch.from_numpy(turned)).numpy()
    np.testing.assert_allclose(torch_angle, angle, atol=1e-6)


def test_slerp_endpoints_midpoint_and_shorter_arc():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = R.axis_angle_to_quaternion(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(R.quaternion_slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(R.quaternion_slerp(q0, q1, 1.0), q1, atol=1e-12)
    np.testing.assert_allclose(
        R.quaternion_slerp(q0, q1, 0.5), R.axis_angle_to_quaternion(np.array([0, 0, np.pi / 4])), atol=1e-12
    )
    # -q1 is the same rotation; the result must not take the long way round
    assert_same_rotation(R.quaternion_slerp(q0, -q1, 0.5), R.axis_angle_to_quaternion(np.array([0, 0, np.pi / 4])))
    t = np.linspace(0, 1, 7)[:, None]
    assert R.quaternion_slerp(q0[None], q1[None], t).shape == (7, 1, 4)


def test_remove_quaternion_sign_flips(quaternions):
    smooth = R.quaternion_slerp(quaternions[0], quaternions[1], np.linspace(0, 1, 30)[:, None])
    flipped = smooth * np.where(np.random.default_rng(2).random((30, 5, 1)) < 0.5, -1.0, 1.0)
    fixed = R.remove_quaternion_sign_flips(flipped)
    assert np.all((fixed[1:] * fixed[:-1]).sum(-1) >= 0)
    assert_same_rotation(fixed, smooth)


def test_remove_quaternion_sign_flips_keeps_the_kept_frames_and_follows_them(quaternions):
    """Keyed frames keep their sign; each frame after one is on the hemisphere of the one before it."""
    smooth = R.quaternion_slerp(quaternions[0], quaternions[1], np.linspace(0, 1, 30)[:, None])
    rng = np.random.default_rng(3)
    flipped = smooth * np.where(rng.random((30, 5, 1)) < 0.5, -1.0, 1.0)
    keep = rng.random((30, 5)) < 0.2
    fixed = R.remove_quaternion_sign_flips(flipped, keep=keep)
    np.testing.assert_array_equal(fixed[keep], flipped[keep])
    following = ~keep[1:]
    assert np.all((fixed[1:] * fixed[:-1]).sum(-1)[following] >= 0)
    assert_same_rotation(fixed, smooth)


NAMES = (
    [
        ("quaternion_to_matrix", lambda q: (q,)),
        ("matrix_to_quaternion", lambda q: (R.quaternion_to_matrix(q),)),
        ("matrix_to_rotation_6d", lambda q: (R.quaternion_to_matrix(q),)),
        ("rotation_6d_to_matrix", lambda q: (R.quaternion_to_rotation_6d(q) * 1.7,)),
        ("quaternion_to_axis_angle", lambda q: (q,)),
        ("axis_angle_to_quaternion", lambda q: (R.quaternion_to_axis_angle(q),)),
        ("axis_angle_to_matrix", lambda q: (R.quaternion_to_axis_angle(q),)),
        ("matrix_to_axis_angle", lambda q: (R.quaternion_to_matrix(q),)),
        ("quaternion_multiply", lambda q: (q[:, 0], q[:, 1])),
        ("quaternion_invert", lambda q: (q,)),
        ("quaternion_apply", lambda q: (q, q[..., 1:])),
        ("remove_quaternion_sign_flips", lambda q: (q,)),
        ("quaternion_slerp", lambda q: (q[:, 0], q[:, 1], np.linspace(0, 1, 64))),
    ]
    + [(f"quaternion_to_euler_angles:{order}", lambda q: (q,)) for order in ORDERS]
    + [(f"euler_angles_to_matrix:{order}", lambda q: (R.quaternion_to_axis_angle(q),)) for order in ORDERS]
)


@pytest.mark.parametrize("name,make_args", NAMES, ids=[n for n, _ in NAMES])
def test_numpy_and_torch_agree(quaternions, name, make_args):
    function_name, _, order = name.partition(":")
    args = make_args(quaternions)
    extra = (order,) if order else ()
    expected = getattr(R, function_name)(*args, *extra)
    got = getattr(RT, function_name)(*(torch.as_tensor(a) for a in args), *extra)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-5)
