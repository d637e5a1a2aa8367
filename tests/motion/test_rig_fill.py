"""The add-on's one call into the core (motionmae_core.motion.rig_fill), on a rig built as arrays: Blender
values in each bone's rotation mode in, the filled values in the same modes out."""

from dataclasses import replace

import numpy as np
import pytest

from motionmae_core.motion import engine, fcurves, retarget, rig_fill, rotations
from motionmae_core.motion.skeleton import Skeleton
from tests.motion.test_engine import EchoModel, ShiftingModel, TurningModel

FRAMES = 31
MODES = ("QUATERNION", "XYZ", "AXIS_ANGLE")  # a bone in each kind of Blender rotation mode


def make_take(key_every: int = 6) -> rig_fill.RigTake:
    heads = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.0, 0.0, 2.0]])
    rest = np.tile(np.eye(4), (3, 1, 1))
    rest[:, :3, 3] = heads
    rig = retarget.Rig(("Hips", "Spine", "Head"), [-1, 0, 1], rest, heads + [0.0, 0.0, 0.5])
    skeleton = retarget.skeleton_from_rest_heads(rig.names, [-1, 0, 1], heads)
    mapping = retarget.Retarget(rig, skeleton, [0, 1, 2], np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    time = np.linspace(0.0, 2.0, FRAMES)[:, None]
    turning = rotations.axis_angle_to_quaternion(
        np.stack([0.9 * np.sin(3 * time[:, 0]), 0.5 * time[:, 0], 0 * time[:, 0]], -1)
    )
    values = [
        turning,
        np.stack([0.4 * np.sin(2 * time[:, 0]), 0.2 * time[:, 0], 3.0 * time[:, 0]], -1),  # z past half a turn
        np.concatenate([0.5 + time, np.tile([[0.0, 1.0, 0.0]], (FRAMES, 1))], axis=1),
    ]
    keyed = np.zeros((FRAMES, 3), dtype=bool)
    keyed[::key_every] = keyed[-1] = True
    return rig_fill.RigTake(
        mapping,
        keyed,
        np.ones(3, dtype=bool),
        [rig_fill.BoneRotation(mode, value) for mode, value in zip(MODES, values, strict=True)],
        np.stack([time[:, 0], 0 * time[:, 0], 0 * time[:, 0]], -1),
    )


def test_the_fill_is_the_engines_on_the_takes_motion():
    take = make_take()
    filled = rig_fill.fill_rig(take, "interpolation")
    motion, curves = rig_fill.model_motion(take)
    expected = engine.fill_motion(motion, take.known, "interpolation", curves)
    np.testing.assert_array_equal(filled.motion.local_quaternions, expected.local_quaternions)
    np.testing.assert_array_equal(filled.motion.root_positions, expected.root_positions)


def test_the_values_come_back_in_each_bones_mode_as_the_filled_motion():
    take = make_take()
    filled = rig_fill.fill_rig(take, "interpolation")
    bone_quaternions = np.stack(
        [
            rig_fill.BoneRotation(mode, values).quaternions()
            for mode, values in zip(MODES, filled.rotations, strict=True)
        ],
        axis=1,
    )
    bone_locations = np.zeros((FRAMES, 3, 3))
    bone_locations[:, 0] = filled.root_locations
    root_positions, local_quaternions = retarget.rig_to_model(take.mapping, bone_quaternions, bone_locations)
    dot = np.abs((rotations.normalize_quaternion(local_quaternions) * filled.motion.local_quaternions).sum(-1))
    np.testing.assert_allclose(dot, 1.0, atol=1e-9)  # the same rotations, in the bones' own values
    np.testing.assert_allclose(root_positions, filled.motion.root_positions, atol=1e-9)


def test_the_curves_through_the_new_keys_stay_continuous():
    take = make_take()
    filled = rig_fill.fill_rig(take, "interpolation")
    quaternions, euler = filled.rotations[0], filled.rotations[1]
    assert np.all((quaternions[1:] * quaternions[:-1]).sum(-1) > 0)  # no sign flip between frames
    assert np.abs(np.diff(euler, axis=0)).max() < 0.5  # no whole-turn jump, though the angle passes pi
    keyed = take.keyed[:, 1]
    np.testing.assert_array_equal(euler[keyed], take.rotations[1].values[keyed])  # the keys' own values


def test_progress_counts_up_to_all_of_the_models_windows():
    take = make_take()
    told = []
    rig_fill.fill_rig(take, EchoModel(take.mapping.skeleton), progress=told.append)
    assert told == sorted(told) and told[-1] == 1.0
    told.clear()
    rig_fill.fill_rig(take, "interpolation", progress=told.append)
    assert told == []  # a baseline runs no windows


def test_fill_gaps_says_which_frames_get_keys_and_refuses_a_take_without_gaps():
    take = make_take()
    in_scope, writable = np.arange(FRAMES) <= 12, np.array([True, True, False])
    filled = rig_fill.fill_gaps(take, "interpolation", in_scope, writable, key_step=2)
    np.testing.assert_array_equal(np.flatnonzero(filled.write[:, 0]), [2, 4, 8, 10])  # keys on 0, 6, 12
    assert not filled.write[:, 2].any() and filled.gaps == 2
    take.keyed[:] = True
    with pytest.raises(rig_fill.NothingToWrite, match="every frame is keyed"):
        rig_fill.fill_gaps(take, "interpolation", in_scope, writable)


def test_a_continuation_keys_the_frames_after_the_last_key():
    take = make_take()
    take.keyed[25:] = False  # the last key on frame 24: 6 frames to predict
    filled = rig_fill.predict_continuation(take, "interpolation", 6, np.ones(3, dtype=bool))
    np.testing.assert_array_equal(np.flatnonzero(filled.write[:, 0]), np.arange(25, 31))
    with pytest.raises(rig_fill.NothingToWrite):
        rig_fill.predict_continuation(take, "interpolation", 6, np.zeros(3, dtype=bool))


def test_a_fill_that_keeps_the_takes_curves_says_so():
    """A model of another body, on a take keyed every 10 frames with a key to hold out (fewer than
    FRAMES_TO_TELL): the fill writes the take's own curves, and says so (the add-on's report); the model of
    the take's own body is trusted. (Keyed every 6 frames, the gaps are short enough for the first guess to
    stand in for the curves: LONGEST_GUESSED_GAP.)"""
    take = make_take(key_every=10)
    skeleton = take.mapping.skeleton
    in_scope, writable = np.ones(FRAMES, dtype=bool), np.ones(3, dtype=bool)
    other_body = Skeleton(skeleton.names, skeleton.parents, 1.5 * skeleton.offsets)
    kept = rig_fill.fill_gaps(take, ShiftingModel(other_body, step=(0.0, 0.05, 0.0)), in_scope, writable)
    assert kept.kept_curves
    _, curves = rig_fill.model_motion(take)
    np.testing.assert_allclose(kept.motion.root_positions, curves.motion.root_positions, atol=1e-12)
    # a change that grows with the distance from the keys, as a first guess's miss does
    trusted = rig_fill.fill_gaps(take, TurningModel(skeleton, angle=0.01, power=2), in_scope, writable)
    assert not trusted.kept_curves
    assert not rig_fill.fill_gaps(take, "interpolation", in_scope, writable).kept_curves


def drawn_through(take: rig_fill.RigTake, keyed: np.ndarray) -> rig_fill.RigTake:
    """The take with each bone's channels and the root's location drawn through ``keyed`` (T, J) alone."""
    return replace(
        take,
        rotations=[
            rig_fill.BoneRotation(rotation.mode, fcurves.bezier_through_keys(rotation.values, keyed[:, joint]))
            for joint, rotation in enumerate(take.rotations)
        ],
        root_locations=fcurves.bezier_through_keys(take.root_locations, keyed[:, 0]),
    )


def test_the_curves_through_fewer_keys_are_blenders_in_each_bones_own_channels():
    """What the model is weighed against on held-out keys: each bone's F-curves drawn again through the keys
    left, channel by channel in the bone's rotation mode (an Euler bone's angles, not its quaternion), and
    the root's location likewise; through all its keys, a take keyed with Blender's curves is itself."""
    take = make_take()
    every_twelfth = np.zeros_like(take.keyed)
    every_twelfth[::12] = every_twelfth[-1] = True
    _, curves = rig_fill.model_motion(take)
    thinned = curves.through(slice(None), every_twelfth)
    _, expected = rig_fill.model_motion(drawn_through(take, every_twelfth))
    np.testing.assert_allclose(thinned.local_quaternions, expected.motion.local_quaternions, atol=1e-12)
    np.testing.assert_allclose(thinned.root_positions, expected.motion.root_positions, atol=1e-12)
    euler = 1  # the XYZ bone: drawn in quaternion components instead, its curve would differ
    in_components = rotations.normalize_quaternion(
        fcurves.bezier_through_keys(thinned.local_quaternions[:, euler], every_twelfth[:, euler])
    )
    assert np.abs(np.abs((in_components * expected.motion.local_quaternions[:, euler]).sum(-1)) - 1).max() > 1e-6

    keyed = drawn_through(take, take.keyed)
    _, keyed_curves = rig_fill.model_motion(keyed)
    again = keyed_curves.through(slice(None), keyed.known)
    np.testing.assert_allclose(again.local_quaternions, keyed_curves.motion.local_quaternions, atol=1e-12)
    np.testing.assert_allclose(again.root_positions, keyed_curves.motion.root_positions, atol=1e-12)


def make_travelling_take(key_every: int = 6) -> rig_fill.RigTake:
    """:func:`make_take`'s rig under a 'Root' bone that carries the travel (an iClone rig's RL_BoneRoot), in an
    object turned and scaled as an FBX import is: the root bone's own location stays still, the Root's
    location and rotation move on every frame, keyed where the joints are."""
    take = make_take(key_every)
    heads = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.0, 0.0, 2.0]])
    rest = np.tile(np.eye(4), (4, 1, 1))
    rest[:, :3, 3] = heads
    world = np.diag([0.01, 0.01, 0.01, 1.0])
    world[:3, :3] = 0.01 * rotations.quaternion_to_matrix(rotations.axis_angle_to_quaternion(np.array([1.57, 0, 0])))
    rig = retarget.Rig(("Root", "Hips", "Spine", "Head"), [-1, 0, 1, 2], rest, heads + [0.0, 0.0, 0.5], world)
    skeleton = take.mapping.skeleton
    mapping = retarget.Retarget(rig, skeleton, [1, 2, 3], np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)), scale=100.0)
    time = np.linspace(0.0, 2.0, FRAMES)
    travel = np.stack([2.0 * time + 0.3 * np.sin(5 * time), 0.2 * np.cos(4 * time), 0 * time], -1)
    facing = rotations.axis_angle_to_quaternion(np.stack([0 * time, 0 * time, 0.8 * time], -1))
    return replace(
        take,
        mapping=mapping,
        root_locations=np.tile([0.0, 0.0, 0.1], (FRAMES, 1)),  # still: the Root moves the body
        chain_poses={0: (rig_fill.BoneRotation("QUATERNION", facing), travel)},
        travel_bone=0,
    )


def test_a_bone_that_carries_the_roots_travel_is_what_the_fill_moves():
    """Where the root's travel is on a bone above the root bone, the filled locations are that bone's, and,
    with the root bone's own location as it was, put the root where the filled motion has it."""
    take = make_travelling_take()
    filled = rig_fill.fill_rig(take, "interpolation")
    bone_quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (FRAMES, 4, 1))
    bone_quaternions[:, 0] = take.chain_poses[0][0].values
    for joint, (mode, values) in enumerate(zip(MODES, filled.rotations, strict=True)):
        bone_quaternions[:, joint + 1] = rig_fill.BoneRotation(mode, values).quaternions()
    bone_locations = np.zeros((FRAMES, 4, 3))
    bone_locations[:, 0], bone_locations[:, 1] = filled.root_locations, take.root_locations
    root_positions, _ = retarget.rig_to_model(take.mapping, bone_quaternions, bone_locations)
    np.testing.assert_allclose(root_positions, filled.motion.root_positions, atol=1e-9)
    keyed = take.keyed[:, 0]
    np.testing.assert_allclose(filled.root_locations[keyed], take.chain_poses[0][1][keyed], atol=1e-12)
    # the fill's root between the keys is the spline's, not the travel bone's curve on every frame
    motion, _ = rig_fill.model_motion(take)
    guessed = engine.fill_motion(motion, take.known, "interpolation").root_positions
    np.testing.assert_allclose(filled.motion.root_positions, guessed, atol=1e-9)
    assert np.abs(filled.root_locations - take.chain_poses[0][1])[~keyed].max() > 1e-3


def test_the_curves_through_fewer_keys_draw_the_travel_bones_location_through_them():
    """What the model is weighed against where a bone above the root carries the travel: that bone's location
    drawn through the keys left, as Blender would (the other bones above the root stay on every frame)."""
    take = make_travelling_take()
    every_twelfth = np.zeros_like(take.keyed)
    every_twelfth[::12] = every_twelfth[-1] = True
    _, curves = rig_fill.model_motion(take)
    thinned = curves.through(slice(None), every_twelfth)
    facing, travel = take.chain_poses[0]
    drawn = replace(
        drawn_through(take, every_twelfth),
        chain_poses={0: (facing, fcurves.bezier_through_keys(travel, every_twelfth[:, 0]))},
    )
    _, expected = rig_fill.model_motion(drawn)
    np.testing.assert_allclose(thinned.root_positions, expected.motion.root_positions, atol=1e-12)
    np.testing.assert_allclose(thinned.local_quaternions, expected.motion.local_quaternions, atol=1e-12)
    assert np.abs(thinned.root_positions - curves.motion.root_positions).max() > 1e-3
