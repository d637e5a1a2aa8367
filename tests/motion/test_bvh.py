"""BVH reading and writing: hand-written files with known answers, real Bandai-Namco files, broken files."""

import numpy as np
import pytest

from motionmae_core.motion import rotations
from motionmae_core.motion.bvh import BVHError, parse_bvh, read_bvh, write_bvh
from motionmae_core.motion.skeleton import Motion, Skeleton

# root: 6 channels with the positions interleaved (Euler order YXZ); Arm: 3 channels XYZ;
# Leg: 6 channels, rotations ZYX before positions; Foot: lower-case names, ZXY; two End Sites
MIXED_BVH = """\
HIERARCHY
ROOT Pelvis
{
\tOFFSET 1 2 3
\tCHANNELS 6 Yrotation Xposition Xrotation Yposition Zrotation Zposition
\tJOINT Arm
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET 2 -10 0
\t\tCHANNELS 6 Zrotation Yrotation Xrotation Xposition Yposition Zposition
\t\tJOINT Foot
\t\t{
\t\t\tOFFSET 0 -8 1
\t\t\tCHANNELS 3 zrotation xrotation yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 3
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.04
90 10 0 20 0 30  90 0 0  0 0 0 7 8 9  90 0 0
30 11 45 21 60 31  10 20 30  15 25 35 7 8 9  5 -10 15
"""

# a moving dummy root with a single child, like Bandai-Namco's joint_Root, but not static
DUMMY_ROOT_BVH = """\
HIERARCHY
ROOT Dummy
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Hips
\t{
\t\tOFFSET 0 90 0
\t\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\t\tJOINT Left
\t\t{
\t\t\tOFFSET 1 0 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 -1 0
\t\t\t}
\t\t}
\t\tJOINT Right
\t\t{
\t\t\tOFFSET -1 0 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0  1 2 3 10 0 0  0 0 0  0 0 0
5 0 -5 0 0 90  1 2 3 0 0 0  0 0 0  0 0 0
"""


def axis_quaternion(axis: str, degrees: float) -> np.ndarray:
    half = np.radians(degrees) / 2
    vector = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}[axis]
    return np.array([np.cos(half), *(np.sin(half) * np.array(vector))])


def chain(*factors: tuple[str, float]) -> np.ndarray:
    """Product of axis rotations, applied right to left: the BVH channel order read left to right."""
    result = np.array([1.0, 0, 0, 0])
    for axis, degrees in factors:
        result = rotations.quaternion_multiply(result, axis_quaternion(axis, degrees))
    return result


def assert_same_rotations(actual, expected, atol=1e-9):
    np.testing.assert_allclose(np.abs((np.asarray(actual) * np.asarray(expected)).sum(-1)), 1.0, atol=atol)


@pytest.fixture
def write_text(tmp_path):
    def write(text: str, name: str = "clip.bvh"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


def test_mixed_channels_orders_and_end_sites(write_text):
    motion = read_bvh(write_text(MIXED_BVH))
    skeleton = motion.skeleton

    assert skeleton.names == ("Pelvis", "Arm", "Leg", "Foot")
    assert skeleton.parents.tolist() == [-1, 0, 0, 2]
    np.testing.assert_array_equal(skeleton.offsets, [[1, 2, 3], [0, 10, 0], [2, -10, 0], [0, -8, 1]])
    assert sorted(skeleton.end_sites) == [1, 3]
    np.testing.assert_array_equal(skeleton.end_sites[1], [0, 5, 0])
    np.testing.assert_array_equal(skeleton.end_sites[3], [0, 0, 3])
    assert motion.frame_time == 0.04 and motion.name == "clip"

    np.testing.assert_array_equal(motion.root_positions, [[10, 20, 30], [11, 21, 31]])
    expected = np.array([
        [chain(("Y", 90)), chain(("X", 90)), chain(), chain(("Z", 90))],
        [
            chain(("Y", 30), ("X", 45), ("Z", 60)),
            chain(("X", 10), ("Y", 20), ("Z", 30)),
            chain(("Z", 15), ("Y", 25), ("X", 35)),
            chain(("Z", 5), ("X", -10), ("Y", 15)),
        ],
    ])  # fmt: skip
    assert_same_rotations(motion.local_quaternions, expected)

    # frame 0: the root turns 90 degrees about Y, which takes (x, y, z) to (z, y, -x); Leg's position
    # channels (7 8 9) are not part of the motion, its constant OFFSET is
    np.testing.assert_allclose(motion.global_positions()[0], [[10, 20, 30], [10, 30, 30], [10, 10, 28], [11, 2, 28]])


def test_parse_bvh_keeps_the_channels_as_written(write_text):
    bvh = parse_bvh(write_text(MIXED_BVH))
    assert [joint.euler_order for joint in bvh.joints] == ["YXZ", "XYZ", "ZYX", "ZXY"]
    assert bvh.channel_values.shape == (2, 18)
    translations = bvh.local_translations()
    np.testing.assert_array_equal(translations[:, 0], [[10, 20, 30], [11, 21, 31]])
    np.testing.assert_array_equal(translations[:, 2], [[7, 8, 9], [7, 8, 9]])  # channels replace OFFSET
    np.testing.assert_array_equal(translations[:, 3], [[0, -8, 1], [0, -8, 1]])


def test_moving_dummy_root_is_folded_into_its_only_child(write_text):
    path = write_text(DUMMY_ROOT_BVH)
    folded = read_bvh(path)
    assert folded.skeleton.names == ("Hips", "Left", "Right")
    assert folded.skeleton.parents.tolist() == [-1, 0, 0]
    assert sorted(folded.skeleton.end_sites) == [1]
    np.testing.assert_array_equal(folded.skeleton.offsets[0], [0, 90, 0])

    # frame 1: the dummy stands at (5, 0, -5) turned 90 degrees about Y, which takes Hips' (1, 2, 3) to (3, 2, -1)
    np.testing.assert_allclose(folded.root_positions, [[1, 2, 3], [8, 2, -6]], atol=1e-12)
    assert_same_rotations(folded.local_quaternions[:, 0], [chain(("Z", 10)), chain(("Y", 90))])
    np.testing.assert_allclose(folded.global_positions()[1, 1], [8, 2, -7], atol=1e-12)

    kept = read_bvh(path, fold_root=False)
    assert kept.skeleton.names == ("Dummy", "Hips", "Left", "Right")
    np.testing.assert_array_equal(kept.root_positions, [[0, 0, 0], [5, 0, -5]])


def test_root_with_several_children_is_not_folded(write_text):
    path = write_text(MIXED_BVH)
    assert read_bvh(path).skeleton.names[0] == "Pelvis"
    with pytest.raises(BVHError, match="cannot fold root 'Pelvis': it has 2 child joints"):
        read_bvh(path, fold_root=True)


@pytest.mark.parametrize("euler_order", ["ZXY", "YZX"])
def test_write_read_round_trip_on_hand_written_file(write_text, tmp_path, euler_order):
    motion = read_bvh(write_text(MIXED_BVH))
    write_bvh(tmp_path / "out.bvh", motion, euler_order=euler_order)
    again = read_bvh(tmp_path / "out.bvh")
    assert again.skeleton.names == motion.skeleton.names
    assert [joint.euler_order for joint in parse_bvh(tmp_path / "out.bvh").joints] == [euler_order] * 4
    np.testing.assert_array_equal(again.skeleton.offsets, motion.skeleton.offsets)
    np.testing.assert_allclose(again.root_positions, motion.root_positions, atol=1e-6)
    assert_same_rotations(again.local_quaternions, motion.local_quaternions, atol=1e-9)


def test_write_lists_joints_depth_first(tmp_path):
    """A skeleton whose indices are not in file order (joint 3 hangs under joint 1) keeps its poses."""
    skeleton = Skeleton(["Root", "A", "B", "C"], [-1, 0, 0, 1], [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    rng = np.random.default_rng(0)
    quaternions = rotations.standardize_quaternion(rotations.normalize_quaternion(rng.normal(size=(3, 4, 4))))
    motion = Motion(skeleton, rng.normal(size=(3, 3)), quaternions, 0.1)
    write_bvh(tmp_path / "out.bvh", motion)
    again = read_bvh(tmp_path / "out.bvh")
    assert again.skeleton.names == ("Root", "A", "C", "B")
    file_order = [0, 1, 3, 2]
    np.testing.assert_allclose(again.global_positions(), motion.global_positions()[:, file_order], atol=1e-5)
    assert_same_rotations(again.local_quaternions, quaternions[:, file_order], atol=1e-9)


def test_write_rejects_orders_bvh_cannot_express(write_text, tmp_path):
    motion = read_bvh(write_text(MIXED_BVH))
    with pytest.raises(ValueError, match="permutation of XYZ"):
        write_bvh(tmp_path / "out.bvh", motion, euler_order="ZXZ")


def bandai_sample(bandai_dir, count):
    files = sorted(bandai_dir.glob("*.bvh"))
    return [files[i] for i in np.linspace(0, len(files) - 1, count).astype(int)]


@pytest.mark.real_data
def test_read_write_read_identity_on_bandai_files(bandai_dir, tmp_path):
    for path in bandai_sample(bandai_dir, 4):
        motion = read_bvh(path)
        assert motion.skeleton.num_joints == 21 and motion.skeleton.names[0] == "Hips"
        write_bvh(tmp_path / path.name, motion)
        again = read_bvh(tmp_path / path.name)

        assert again.skeleton.names == motion.skeleton.names, path.name
        np.testing.assert_array_equal(again.skeleton.parents, motion.skeleton.parents)
        np.testing.assert_allclose(again.skeleton.offsets, motion.skeleton.offsets, atol=1e-9)
        assert again.skeleton.end_sites.keys() == motion.skeleton.end_sites.keys()
        assert again.frame_time == motion.frame_time and again.num_frames == motion.num_frames
        np.testing.assert_allclose(again.root_positions, motion.root_positions, atol=1e-6)
        np.testing.assert_allclose(again.local_quaternions, motion.local_quaternions, atol=1e-6)
        np.testing.assert_allclose(again.global_positions(), motion.global_positions(), atol=1e-4)


def forward_kinematics_with_translations(local_quaternions, local_translations, parents):
    """Textbook FK with 4x4 transforms and a translation per joint and frame."""
    num_frames, num_joints = local_quaternions.shape[:2]
    world = []
    for joint in range(num_joints):
        local = np.zeros((num_frames, 4, 4))
        local[:, :3, :3] = rotations.quaternion_to_matrix(local_quaternions[:, joint])
        local[:, :3, 3] = local_translations[:, joint]
        local[:, 3, 3] = 1.0
        world.append(local if parents[joint] < 0 else world[parents[joint]] @ local)
    return np.stack([transform[:, :3, 3] for transform in world], axis=1)


@pytest.mark.real_data
def test_folded_bandai_root_matches_fk_of_the_unfolded_skeleton(bandai_dir):
    path = bandai_sample(bandai_dir, 1)[0]
    folded = read_bvh(path)
    unfolded = read_bvh(path, fold_root=False)
    assert unfolded.skeleton.num_joints == 22 and unfolded.skeleton.names[:2] == ("joint_Root", "Hips")
    assert folded.skeleton.num_joints == 21 and folded.skeleton.names == unfolded.skeleton.names[1:]
    np.testing.assert_allclose(folded.local_quaternions[:, 1:], unfolded.local_quaternions[:, 2:], atol=1e-12)

    # joint_Root and Hips move with their position channels, every other joint sits at its OFFSET
    translations = np.repeat(unfolded.skeleton.offsets[None], unfolded.num_frames, axis=0)
    translations[:, :2] = parse_bvh(path).local_translations()[:, :2]
    expected = forward_kinematics_with_translations(unfolded.local_quaternions, translations, unfolded.skeleton.parents)
    np.testing.assert_allclose(folded.global_positions(), expected[:, 1:], atol=1e-9)


def broken_variants():
    """(case, edit of MIXED_BVH's lines, line the error must name, words it must say)."""
    lines = MIXED_BVH.splitlines()
    arm_channels = lines.index("\t\tCHANNELS 3 Xrotation Yrotation Zrotation")
    first_frame = lines.index("MOTION") + 3

    def replace(index, text):
        return lambda ls: ls[:index] + [text] + ls[index + 1 :]

    return [
        ("missing HIERARCHY", lambda ls: ls[1:], 1, "does not start with HIERARCHY"),
        ("unknown channel", replace(arm_channels, "\t\tCHANNELS 3 Xrotation Yrotation Wrotation"), arm_channels + 1,
         "unknown channel name 'Wrotation'"),
        ("non-numeric OFFSET", replace(2 + 1, "\tOFFSET 1 two 3"), 4, "must be a number"),
        ("hierarchy cut short", lambda ls: ls[:12], 12, "file ends in the HIERARCHY"),
        ("too few values", replace(first_frame, "90 10 0 20 0 30  90 0 0  0 0 0 7 8 9  90 0"), first_frame + 1,
         "expected 18 values"),
        ("non-numeric value", replace(first_frame + 1, lines[first_frame + 1].replace("45", "4x5")), first_frame + 2,
         "'4x5' is not a number"),
        ("missing frame", lambda ls: ls[:-1], first_frame + 1, "ends after 1 of the 2 frames"),
        ("last line cut", lambda ls: ls[:-1] + [ls[-1][:20]], first_frame + 2, "expected 18 values"),
        ("extra frame", lambda ls: ls + [ls[-1]], first_frame + 3, "more frame lines than the 2"),
        ("bad frame count", replace(first_frame - 2, "Frames: two"), first_frame - 1, "whole number"),
        ("no MOTION", lambda ls: ls[: first_frame - 3], first_frame - 3, "without a MOTION block"),
        ("no frames", replace(first_frame - 2, "Frames: 0"), first_frame - 1, "'Frames: 0': the file holds no motion"),
        # a single non-finite value anywhere is refused when reading, naming its line, frame and channel
        ("nan in the first frame", replace(first_frame, "90 10 0 nan 0 30  90 0 0  0 0 0 7 8 9  90 0 0"),
         first_frame + 1, "frame 0, channel Yposition of joint 'Pelvis': 'nan' is not a finite number"),
        ("inf in the last frame", replace(first_frame + 1, "30 11 45 21 60 31  10 20 30  15 25 35 7 8 9  inf -10 15"),
         first_frame + 2, "frame 1, channel Zrotation of joint 'Foot': 'inf' is not a finite number"),
        ("overflow to inf", replace(first_frame + 1, lines[first_frame + 1].replace("35", "-1e999")),
         first_frame + 2, "channel Xrotation of joint 'Leg': '-1e999' is not a finite number"),
        ("nan after a blank line", lambda ls: ls[:-1] + ["", ls[-1].replace("21", "NaN")], first_frame + 3,
         "frame 1, channel Yposition of joint 'Pelvis': 'NaN'"),
        ("nan OFFSET", replace(3, "\tOFFSET 1 nan 3"), 4, "OFFSET Y must be a finite number, found 'nan'"),
        ("inf End Site", replace(lines.index("\t\t\tOFFSET 0 5 0"), "\t\t\tOFFSET 0 inf 0"),
         lines.index("\t\t\tOFFSET 0 5 0") + 1, "OFFSET Y must be a finite number, found 'inf'"),
        *[(f"frame time {value}", replace(first_frame - 1, f"Frame Time: {value}"), first_frame,
           f"frame time {value} s is not a frame rate a take can have")
          for value in ("inf", "nan", "1e-300", "0", "-0.04", "5")],
    ]  # fmt: skip


@pytest.mark.parametrize("case, edit, line, words", broken_variants(), ids=[v[0] for v in broken_variants()])
def test_broken_files_raise_naming_file_and_line(write_text, case, edit, line, words):
    path = write_text("\n".join(edit(MIXED_BVH.splitlines())) + "\n", name="broken.bvh")
    with pytest.raises(BVHError) as error:
        read_bvh(path)
    message = str(error.value)
    assert message.startswith(f"{path}, line {line}: "), message
    assert words in message
    assert error.value.line == line and isinstance(error.value, ValueError)


def test_fast_and_slow_frame_rates_are_read(write_text):
    lines = MIXED_BVH.splitlines()
    frame_time_line = lines.index("Frame Time: 0.04")
    for value in ("0.0001", "0.004166667", "1"):
        lines[frame_time_line] = f"Frame Time: {value}"
        assert read_bvh(write_text("\n".join(lines) + "\n")).frame_time == float(value)


def chain_skeleton(num_joints: int) -> Skeleton:
    """A rope: every joint the child of the one before it."""
    offsets = np.tile([0.0, 1.0, 0.0], (num_joints, 1))
    return Skeleton(
        [f"Link{j}" for j in range(num_joints)], np.arange(num_joints) - 1, offsets, {num_joints - 1: offsets[0]}
    )


def test_a_chain_of_1100_joints_is_read_and_written_without_recursion(tmp_path):
    skeleton = chain_skeleton(1100)
    rng = np.random.default_rng(0)
    quaternions = rotations.standardize_quaternion(rotations.normalize_quaternion(rng.normal(size=(2, 1100, 4))))
    motion = Motion(skeleton, rng.normal(size=(2, 3)), quaternions, 1 / 30)
    write_bvh(tmp_path / "rope.bvh", motion)
    again = read_bvh(tmp_path / "rope.bvh", fold_root=False)
    assert again.skeleton.names == skeleton.names
    np.testing.assert_array_equal(again.skeleton.parents, skeleton.parents)
    assert_same_rotations(again.local_quaternions, quaternions, atol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_write_refuses_non_finite_motion_and_writes_nothing(write_text, tmp_path, bad):
    motion = read_bvh(write_text(MIXED_BVH))
    motion.root_positions[1, 2] = bad
    with pytest.raises(ValueError, match="frame 1 is not finite"):
        write_bvh(tmp_path / "out.bvh", motion)
    assert not (tmp_path / "out.bvh").exists()
