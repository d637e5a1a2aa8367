"""motionmae_core.motion.retarget: Blender pose values <-> the model's motion, against Blender's own math."""

import numpy as np
import pytest

from motionmae_core.motion import retarget
from motionmae_core.motion import rotations as R


@pytest.fixture
def quaternions():
    rng = np.random.default_rng(1)
    return R.standardize_quaternion(R.normalize_quaternion(rng.normal(size=(50, 4))))


@pytest.fixture
def rest_rotations():
    rng = np.random.default_rng(2)
    return R.quaternion_to_matrix(R.normalize_quaternion(rng.normal(size=(3, 4))))


def test_pose_and_model_rotations_round_trip(quaternions, rest_rotations):
    pose = quaternions[:48].reshape(16, 3, 4)
    local = retarget.pose_to_model_rotations(pose, rest_rotations)
    np.testing.assert_allclose(retarget.model_to_pose_rotations(local, rest_rotations), pose, atol=1e-12)


def test_rest_pose_is_identity_in_model_axes(rest_rotations):
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    np.testing.assert_allclose(retarget.pose_to_model_rotations(identity, rest_rotations), identity, atol=1e-12)


def test_root_positions_round_trip_and_rest_head():
    rng = np.random.default_rng(3)
    rest = np.eye(4)
    rest[:3, :3] = R.quaternion_to_matrix(R.normalize_quaternion(rng.normal(size=4)))
    rest[:3, 3] = [1.0, -2.0, 90.0]
    locations = rng.normal(size=(10, 3))
    positions = retarget.pose_to_model_root_positions(locations, rest)
    np.testing.assert_allclose(retarget.model_to_pose_root_locations(positions, rest), locations, atol=1e-12)
    # at rest the root sits at its rest head, Blender's Z up being the model's Y up
    np.testing.assert_allclose(retarget.pose_to_model_root_positions(np.zeros((1, 3)), rest), [[1.0, 90.0, 2.0]])


def test_skeleton_offsets_in_model_axes():
    heads = np.array([[0.0, 0.0, 90.0], [0.0, 0.0, 100.0], [10.0, -5.0, 100.0]])
    skeleton = retarget.skeleton_from_rest_heads(["Hips", "Spine", "Arm"], [-1, 0, 1], heads)
    np.testing.assert_allclose(skeleton.offsets[1:], [[0.0, 10.0, 0.0], [10.0, 0.0, 5.0]])


@pytest.mark.parametrize("mode", retarget.BLENDER_EULER_MODES)
def test_euler_round_trip_and_compatibility(mode):
    # a turn that passes +-180 degrees about every axis: plain conversion would jump by 2 pi there
    t = np.linspace(0.0, 1.0, 40)
    euler = np.stack([3.5 * t, 0.4 * np.sin(6 * t), -3.8 * t], axis=-1)
    q = retarget.blender_euler_to_quaternion(euler, mode)
    keyed = np.zeros(40, dtype=bool)
    keyed[0] = True
    result = retarget.quaternion_to_blender_euler(q, mode, euler, keyed)
    np.testing.assert_allclose(np.abs((retarget.blender_euler_to_quaternion(result, mode) * q).sum(-1)), 1.0)
    assert np.abs(np.diff(result, axis=0)).max() < 0.5
    np.testing.assert_array_equal(result[0], euler[0])


def test_euler_keeps_keyed_values_exactly():
    euler = np.array([[7.0, 0.1, -7.0], [0.0, 0.0, 0.0], [0.2, 0.1, 0.0]])
    keyed = np.array([True, False, True])
    result = retarget.quaternion_to_blender_euler(
        retarget.blender_euler_to_quaternion(euler, "XYZ"), "XYZ", euler, keyed
    )
    np.testing.assert_array_equal(result[keyed], euler[keyed])
    # the new frame continues from the wound-up key before it rather than from the principal values
    assert abs(result[1, 0] - 2 * np.pi) < 1e-9 and abs(result[1, 2] + 2 * np.pi) < 1e-9


def test_axis_angle_round_trip(quaternions):
    axis_angle = retarget.quaternion_to_blender_axis_angle(quaternions)
    np.testing.assert_allclose(retarget.blender_axis_angle_to_quaternion(axis_angle), quaternions, atol=1e-12)
    np.testing.assert_allclose(retarget.quaternion_to_blender_axis_angle([1.0, 0, 0, 0]), [0.0, 0.0, 1.0, 0.0])


@pytest.mark.blender
@pytest.mark.parametrize("mode", retarget.BLENDER_EULER_MODES)
def test_euler_and_axis_angle_match_mathutils(bpy_module, mode):
    from mathutils import Euler, Quaternion

    rng = np.random.default_rng(4)
    euler = rng.uniform(-3.0, 3.0, size=(20, 3))
    expected = np.array([list(Euler(e, mode).to_quaternion()) for e in euler])
    np.testing.assert_allclose(
        np.abs((retarget.blender_euler_to_quaternion(euler, mode) * expected).sum(-1)), 1.0, atol=1e-6
    )
    # Blender's own compatible conversion, frame by frame from a wound-up start
    previous = Euler((7.0, -6.5, 13.0), mode)
    q = retarget.blender_euler_to_quaternion(euler, mode)
    keyed = np.zeros(21, dtype=bool)
    keyed[0] = True
    ours = retarget.quaternion_to_blender_euler(
        np.concatenate([retarget.blender_euler_to_quaternion(np.array(previous)[None], mode), q]),
        mode,
        np.concatenate([np.array(previous)[None], np.zeros((20, 3))]),
        keyed,
    )
    theirs = []
    for quaternion in q:
        previous = Quaternion(quaternion).to_euler(mode, previous)
        theirs.append(list(previous))
    np.testing.assert_allclose(ours[1:], theirs, atol=1e-5)

    axis_angle = retarget.quaternion_to_blender_axis_angle(q)
    for values, quaternion in zip(axis_angle, q, strict=True):
        rotation = Quaternion(values[1:], values[0])
        assert abs(abs(np.dot(list(rotation), quaternion)) - 1.0) < 1e-6  # mathutils is single precision
