"""A fill keeps no one-frame bone turn over SNAP_DEGREES that the curves it replaces lack."""

import numpy as np
import pytest

from motionmae_core.motion import rotations, snaps
from motionmae_core.motion.skeleton import Skeleton, forward_kinematics_quaternion

CHAIN = Skeleton(names=("Hips", "Thigh", "Shin", "Foot"), parents=[-1, 0, 1, 2], offsets=np.eye(4, 3) + [0, -1, 0])


def turning(num_frames: int, degrees_per_frame: np.ndarray) -> np.ndarray:
    """(T, J, 4): each joint turning about X at its own steady rate."""
    angles = np.radians(np.arange(num_frames)[:, None] * degrees_per_frame)
    return rotations.axis_angle_to_quaternion(angles[..., None] * [1.0, 0.0, 0.0])


def world_turns(local_quaternions: np.ndarray) -> np.ndarray:
    world = forward_kinematics_quaternion(local_quaternions, np.zeros((len(local_quaternions), 3)), CHAIN)[0]
    return snaps.one_frame_turns(world)


def keyed_every(num_frames: int, k: int) -> np.ndarray:
    known = np.zeros((num_frames, CHAIN.num_joints), dtype=bool)
    known[::k] = True
    return known


def test_one_frame_turns_of_a_steady_turn():
    turns = snaps.one_frame_turns(turning(5, np.array([10.0, 0.0, 45.0, 179.0])))
    np.testing.assert_allclose(turns, np.broadcast_to([10.0, 0.0, 45.0, 179.0], (4, 4)), atol=1e-6)


def test_a_snap_next_to_a_key_is_taken_back_and_the_keys_stay():
    base = turning(21, np.array([0.0, 2.0, 3.0, 1.0]))
    known = keyed_every(21, 10)
    filled = base.copy()
    # the model's frame after the key at 10 puts the shin 50 degrees off the key, the foot with it
    filled[11:16, 2] = rotations.quaternion_multiply(filled[11:16, 2], rotations.axis_angle_to_quaternion([0.9, 0, 0]))
    assert world_turns(filled)[10, 2:].min() > 45.0
    result = snaps.without_new_snaps(filled, base, known, CHAIN)
    assert world_turns(result).max() <= snaps.SNAP_DEGREES
    np.testing.assert_array_equal(result[known], filled[known])
    np.testing.assert_array_equal(result[:11], filled[:11])  # the gap before the key has no snap: unchanged


def test_a_child_is_taken_back_in_world_space_with_its_snapping_parent():
    base = turning(21, np.array([0.0, 1.0, 1.0, 1.0]))
    known = keyed_every(21, 10)
    filled = base.copy()
    # the thigh snaps at frame 5 and the foot snaps on its own at frame 15
    filled[5:10, 1] = rotations.quaternion_multiply(filled[5:10, 1], rotations.axis_angle_to_quaternion([0.8, 0, 0]))
    filled[15:20, 3] = rotations.quaternion_multiply(filled[15:20, 3], rotations.axis_angle_to_quaternion([0, 0.7, 0]))
    result = snaps.without_new_snaps(filled, base, known, CHAIN)
    assert world_turns(result).max() <= snaps.SNAP_DEGREES


def shin_at(degrees: np.ndarray) -> np.ndarray:
    """(T, J, 4): the shin turned about X by ``degrees`` (T,) per frame, every other joint at rest."""
    quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (len(degrees), CHAIN.num_joints, 1))
    quaternions[:, 2] = rotations.axis_angle_to_quaternion(np.radians(degrees)[:, None] * [1.0, 0.0, 0.0])
    return quaternions


def test_turns_the_keys_force_are_kept():
    # keys at 10 and 12, 80 degrees apart: any motion through them turns the shin 40 degrees in some frame
    known = keyed_every(21, 10)
    known[12] = True
    filled = shin_at(np.select([np.arange(21) == 11, np.arange(21) > 11], [38.0, 80.0], 0.0))
    assert world_turns(filled)[11, 2] == pytest.approx(42.0)
    result = snaps.without_new_snaps(filled, shin_at(np.zeros(21)), known, CHAIN)
    assert world_turns(result)[10:12, 2].max() == pytest.approx(40.0, abs=1e-4)  # the even turn's
    even = shin_at(np.select([np.arange(21) == 11, np.arange(21) > 11], [40.0, 80.0], 0.0))
    np.testing.assert_array_equal(snaps.without_new_snaps(even, shin_at(np.zeros(21)), known, CHAIN), even)


def test_a_snap_of_the_base_that_the_keys_do_not_force_is_taken_back_too():
    # the curves turn the shin 40 degrees between frames 14 and 15, the keys at 10 and 20 by 40 in all;
    # the fill turns it 35 and then 5
    base = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0))
    filled = shin_at(np.select([np.arange(21) == 15, np.arange(21) > 15], [35.0, 40.0], 0.0))
    known = keyed_every(21, 10)
    assert world_turns(filled)[14, 2] > snaps.SNAP_DEGREES
    result = snaps.without_new_snaps(filled, base, known, CHAIN)
    assert world_turns(result).max() <= snaps.SNAP_DEGREES
    np.testing.assert_array_equal(result[known], filled[known])


def test_beyond_the_last_key_the_bases_own_turns_are_allowed():
    base = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0))
    filled = shin_at(np.select([np.arange(21) == 15, np.arange(21) > 15], [35.0, 40.0], 0.0))
    known = keyed_every(21, 10)
    known[20] = False  # frames 11-20 come after the last key
    np.testing.assert_array_equal(snaps.without_new_snaps(filled, base, known, CHAIN), filled)


def test_a_gap_the_fill_leaves_as_the_base_keeps_the_bases_turns():
    # where the model was not trusted the fill is the take's own curves, snaps and all: nothing to take back
    base = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0))
    np.testing.assert_array_equal(snaps.without_new_snaps(base.copy(), base, keyed_every(21, 10), CHAIN), base)


def test_a_turn_from_one_key_to_the_next_is_the_keys_own():
    keyed = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0))
    known = keyed_every(21, 10)
    known[14:16] = True  # the 40-degree turn lies between two keys, with no frame to fill between them
    np.testing.assert_array_equal(snaps.without_new_snaps(keyed.copy(), shin_at(np.zeros(21)), known, CHAIN), keyed)


def test_a_turn_the_takes_curves_have_is_the_animators_and_kept():
    """The take's own curves turn the shin 40 degrees in a frame (a spinning kick, as the animator's keys give
    it); a fill that all but keeps them, turning 40.1 degrees there, is taken back only as far as the curves'
    turn where the base is those curves, and to the even turn's bound where they are not given or not the base."""
    curves = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0))
    filled = shin_at(np.where(np.arange(21) >= 15, 40.0, 0.0) + 0.1 * (np.arange(21) == 15))
    known = keyed_every(21, 10)
    assert world_turns(filled)[14, 2] == pytest.approx(40.1)
    kept = world_turns(snaps.without_new_snaps(filled, curves, known, CHAIN, curves=curves))
    assert kept[14, 2] == pytest.approx(40.0, abs=0.05)
    assert world_turns(snaps.without_new_snaps(filled, curves, known, CHAIN)).max() <= snaps.SNAP_DEGREES
    # where the base is not the curves (the first guess, in short gaps) their turns are not what the fill was
    # made from: taken back as without them
    guess = shin_at(np.where(np.arange(21) >= 15, 39.0, 0.0))
    assert world_turns(snaps.without_new_snaps(filled, guess, known, CHAIN, curves=curves)).max() <= snaps.SNAP_DEGREES
