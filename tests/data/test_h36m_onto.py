"""Human3.6M carried onto Bandai-Namco's skeleton: every bone points as Human3.6M's, upright, on the floor,
at the target's frame rate, and packed so that it trains like Bandai-Namco's own clips."""

import dataclasses

import numpy as np
import pytest
from click.testing import CliRunner

from motionmae_core.app.cli import main
from motionmae_core.data import h36m, h36m_onto, windows
from motionmae_core.motion import bvh, rotations
from motionmae_core.motion.skeleton import forward_kinematics_quaternion

BANDAI_FILES = (
    "dataset-2_walk_normal_001.bvh",
    "dataset-2_run_normal_001.bvh",
    "dataset-2_wave-both-hands_normal_001.bvh",
)


@pytest.fixture(scope="module")
def walking(h36m_dir):
    return h36m.h36m_sequence_to_motion(h36m.read_h36m_sequence(h36m_dir / "S1" / "walking_1.txt"))


@pytest.fixture(scope="module")
def onto(bandai_dir, walking):
    bandai = bvh.read_bvh(bandai_dir / BANDAI_FILES[0])
    return h36m_onto.h36m_onto(bandai.skeleton, walking, floor_height=4.0)


@pytest.mark.real_data
def test_every_mapped_bone_points_as_human36m_does(onto, walking):
    take = dataclasses.replace(
        walking, root_positions=walking.root_positions[:400], local_quaternions=walking.local_quaternions[:400]
    )
    roots, quaternions = h36m_onto.carry_onto(onto, take, frame_time=take.frame_time)  # no resampling
    target = onto.retarget.skeleton
    _, carried = forward_kinematics_quaternion(quaternions, roots, target)
    _, source = forward_kinematics_quaternion(take.local_quaternions, take.root_positions, take.skeleton)
    turn = h36m_onto.upright_turn(source)
    source = rotations.quaternion_apply(turn, source)
    source_index = {name: take.skeleton.names.index(h36m_onto.BANDAI_NAMCO_JOINTS[name]) for name in target.names}
    for joint, parent in enumerate(target.parents):
        if parent < 0 or len(target.children(parent)) > 1:
            continue  # from the hips and the chest, bones of other proportions point their best fit
        carried_bone = carried[:, joint] - carried[:, parent]
        source_bone = source[:, source_index[target.names[joint]]] - source[:, source_index[target.names[parent]]]
        cosine = (carried_bone * source_bone).sum(-1) / np.linalg.norm(carried_bone, axis=-1)
        cosine /= np.linalg.norm(source_bone, axis=-1)
        assert cosine.min() > 0.9999, target.names[joint]


@pytest.mark.real_data
def test_a_carried_walk_stands_up_on_the_floor_at_the_target_rate(onto, walking):
    roots, quaternions = h36m_onto.carry_onto(onto, walking, frame_time=1 / 30)
    assert len(roots) == int(np.floor((len(walking.root_positions) - 1) * 0.6)) + 1
    _, positions = forward_kinematics_quaternion(quaternions, roots, onto.retarget.skeleton)
    names = onto.retarget.skeleton.names
    assert np.all(positions[:, names.index("Head"), 1] > positions[:, 0, 1] + 30.0)  # head above hips (cm)
    # a walk travels on level ground: its hips rise and fall by centimetres over metres of travel
    assert np.ptp(roots[:, 1]) < 10.0 and np.ptp(roots[:, [0, 2]], axis=0).max() > 150.0
    lowest = positions[..., 1].min(axis=-1)
    assert np.percentile(lowest, h36m_onto.FLOOR_PERCENTILE) == pytest.approx(4.0)
    # at 30 fps the walk keeps its speed (Human3.6M's S1 walks at 0.67 m/s, median; the body is 0.91 its size)
    speed = np.linalg.norm(np.diff(roots[:, [0, 2]], axis=0), axis=-1) * 30
    assert 50.0 < np.median(speed) < 70.0


def test_human36m_takes_in_a_pack_split_by_subject():
    assert windows.detect_dataset(["h36m_S1_walking_1", "h36m_S5_sitting_2"]) == "h36m-onto"
    assert windows.split_of("h36m_S5_sitting_2", "h36m-onto") == "test"
    assert windows.split_of("h36m_S11_walkingdog_1", "h36m-onto") == "train"
    assert windows.content_of("h36m_S11_walkingdog_1", "h36m-onto") == "walkingdog"


@pytest.mark.real_data
def test_pack_onto_writes_human36m_that_trains_like_bandai_namco(tmp_path, h36m_dir, bandai_dir):
    h36m_subset, bandai_subset = tmp_path / "h3.6m", tmp_path / "bandai"
    bandai_subset.mkdir()
    for name in BANDAI_FILES:
        (bandai_subset / name).symlink_to(bandai_dir / name)
    for take in ("S1/walking_1.txt", "S1/greeting_1.txt", "S5/walking_1.txt"):
        (h36m_subset / take).parent.mkdir(parents=True, exist_ok=True)
        (h36m_subset / take).symlink_to(h36m_dir / take)
    pack = tmp_path / "h36m.npz"
    result = CliRunner().invoke(main, ["pack", str(h36m_subset), str(pack), "--onto", str(bandai_subset)])
    assert result.exit_code == 0, result.output
    clips = windows.load_clips(pack, "train")
    assert clips.files == ("h36m_S1_greeting_1", "h36m_S1_walking_1")  # S5 is the test split
    bandai = bvh.read_bvh(bandai_dir / BANDAI_FILES[0])
    assert clips.skeleton.names == bandai.skeleton.names and clips.frame_time == pytest.approx(bandai.frame_time)
    carried = windows.load_windows(pack, "train", 65, 20)
    assert len(carried) > 0 and carried.local_quaternions.shape[-2:] == (21, 4)
    with pytest.raises(ValueError, match="test split"):
        windows.load_clips(pack, "test")


@pytest.mark.real_data
def test_twisted_to_the_targets_hinges_the_knees_bend_about_the_targets_axes_in_the_same_poses(
    bandai_dir, walking, onto
):
    bandai = [bvh.read_bvh(bandai_dir / name) for name in BANDAI_FILES]
    target_rotations = np.concatenate([motion.local_quaternions for motion in bandai])
    twisted = h36m_onto.h36m_onto(bandai[0].skeleton, walking, 4.0, target_rotations)
    plain_roots, plain = h36m_onto.carry_onto(onto, walking, 1 / 30)
    twisted_roots, carried = h36m_onto.carry_onto(twisted, walking, 1 / 30)
    skeleton = onto.retarget.skeleton
    for name in h36m_onto.HINGES:
        joint = skeleton.names.index(name)
        # a twist about the bone above turns the hinge's axis about that bone: across it, the axes agree
        bone = skeleton.offsets[joint] / np.linalg.norm(skeleton.offsets[joint])
        target_axis, carried_axis = (
            h36m_onto._hinge_axis(quaternions[:, joint]) for quaternions in (target_rotations, carried)
        )
        target_across, carried_across = (axis - (axis @ bone) * bone for axis in (target_axis, carried_axis))
        cosine = target_across @ carried_across / np.linalg.norm(target_across) / np.linalg.norm(carried_across)
        assert cosine > np.cos(np.radians(3.0)), name
    # a twist about a bone moves no joint
    np.testing.assert_allclose(
        forward_kinematics_quaternion(carried, twisted_roots, skeleton)[1],
        forward_kinematics_quaternion(plain, plain_roots, skeleton)[1],
        atol=1e-6,
    )
