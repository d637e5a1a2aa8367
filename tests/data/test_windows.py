"""Dataset windows: split rules, window starts, centring and facing, FK signs, the cache."""

import os

import numpy as np
import pytest

from motionmae_core.data import windows
from motionmae_core.motion import rotations
from motionmae_core.motion.bvh import read_bvh, write_bvh
from motionmae_core.motion.skeleton import Motion, Skeleton, forward_kinematics, forward_kinematics_quaternion

BANDAI_SUBSET = [f"dataset-2_walk_normal_{number:03d}.bvh" for number in (1, 2, 5, 10)]


def make_skeleton() -> Skeleton:
    # the root has three children, as LAFAN1's Hips does, so the BVH reader keeps it as the root
    return Skeleton(
        names=("Hips", "Spine", "LeftLeg", "RightLeg", "Head"),
        parents=[-1, 0, 0, 0, 1],
        offsets=[[0, 0, 0], [0, 10, 0], [5, -8, 0], [-5, -8, 0], [0, 12, 1]],
    )


def random_windows(num_windows=6, window=20, seed=0):
    rng = np.random.default_rng(seed)
    skeleton = make_skeleton()
    time = np.linspace(0, 2, window)[None, :, None, None]
    axis_angle = rng.uniform(-3, 3, size=(num_windows, 1, 5, 3)) + 0.5 * np.sin(time * rng.uniform(1, 3, (1, 1, 5, 3)))
    quaternions = rotations.remove_quaternion_sign_flips(
        np.moveaxis(rotations.axis_angle_to_quaternion(axis_angle), 1, 0)
    )
    roots = rng.normal(scale=100, size=(num_windows, 1, 3)) + np.cumsum(rng.normal(size=(num_windows, window, 3)), 1)
    return skeleton, roots, np.moveaxis(quaternions, 0, 1)


def facing(root_quaternions):
    local_y = np.broadcast_to([0.0, 1.0, 0.0], root_quaternions.shape[:-1] + (3,))
    return rotations.quaternion_apply(root_quaternions, local_y)


@pytest.mark.parametrize(
    "num_frames, window, offset, starts",
    [
        (100, 50, 20, [0, 20, 40]),
        (70, 50, 20, [0]),
        (51, 50, 20, [0]),
        (50, 50, 20, []),
        (10, 50, 20, []),
        (300, 65, 40, [0, 40, 80, 120, 160, 200]),
    ],
)
def test_window_starts_need_start_plus_window_below_frame_count(num_frames, window, offset, starts):
    np.testing.assert_array_equal(windows.window_starts(num_frames, window, offset), starts)


@pytest.mark.parametrize(
    "name, split",
    [
        ("dataset-2_walk_normal_005.bvh", "test"),
        ("dataset-2_walk_normal_001.bvh", "train"),
        ("dataset-2_walk-turn-left_active_010.bvh", "test"),
        ("dataset-2_raise-up-both-hands_youthful_024.bvh", "train"),
        ("dataset-2_run_masculine_100.bvh", "test"),
    ],
)
def test_bandai_split_by_clip_number(name, split):
    assert windows.split_of(name, "bandai") == split


@pytest.mark.parametrize(
    "name, split",
    [
        ("aiming1_subject5.bvh", "test"),
        ("fallAndGetUp2_subject5.bvh", "test"),
        ("walk1_subject1.bvh", "train"),
        ("pushAndStumble1_subject4.bvh", "train"),
    ],
)
def test_lafan1_split_by_subject(name, split):
    assert windows.split_of(name, "lafan1") == split


def test_the_content_is_read_from_the_file_name():
    assert windows.content_of("dataset-2_walk-turn-left_active_010.bvh", "bandai") == "walk-turn-left"
    assert windows.content_of("dataset-1_byebye_normal_003.bvh", "bandai1") == "byebye"
    assert windows.content_of("fallAndGetUp2_subject5.bvh", "lafan1") == "fallAndGetUp"
    with pytest.raises(ValueError, match="not a bandai1 file name"):
        windows.content_of("dataset-2_walk_normal_001.bvh", "bandai1")


def test_dataset_is_detected_from_names():
    assert windows.detect_dataset(["dataset-2_walk_normal_001.bvh", "dataset-2_run_active_005.bvh"]) == "bandai"
    assert windows.detect_dataset(["aiming1_subject1.bvh", "walk3_subject5.bvh"]) == "lafan1"
    with pytest.raises(ValueError, match="cannot tell the dataset"):
        windows.detect_dataset(["aiming1_subject1.bvh", "dataset-2_walk_normal_001.bvh"])
    with pytest.raises(ValueError, match="not a lafan1 file name"):
        windows.split_of("dataset-2_walk_normal_001.bvh", "lafan1")


def test_preparation_centres_xz_and_faces_plus_x_at_frame_9():
    skeleton, roots, quaternions = random_windows()
    prepared_roots, prepared_quaternions = windows.prepare_windows(roots, quaternions)

    np.testing.assert_allclose(prepared_roots[..., [0, 2]].mean(axis=1), 0.0, atol=1e-9)
    np.testing.assert_allclose(prepared_roots[..., 1], roots[..., 1])  # height untouched
    facing_at_9 = facing(prepared_quaternions[:, 9, 0])
    np.testing.assert_allclose(facing_at_9[:, 2], 0.0, atol=1e-9)
    assert np.all(facing_at_9[:, 0] > 0)
    np.testing.assert_array_equal(prepared_quaternions[..., 1:, :], quaternions[..., 1:, :])


def test_preparation_is_a_turn_about_y_of_the_whole_window():
    skeleton, roots, quaternions = random_windows()
    prepared_roots, prepared_quaternions = windows.prepare_windows(roots, quaternions)
    _, positions = forward_kinematics_quaternion(quaternions, roots, skeleton)
    _, prepared_positions = forward_kinematics_quaternion(prepared_quaternions, prepared_roots, skeleton)

    # rigid: distances between any two joints at any two frames of a window are kept
    def distances(p):
        flat = p.reshape(p.shape[0], -1, 3)
        return np.linalg.norm(flat[:, :, None] - flat[:, None], axis=-1)

    np.testing.assert_allclose(distances(prepared_positions), distances(positions), atol=1e-8)
    # and vertical: every joint keeps its height
    np.testing.assert_allclose(prepared_positions[..., 1], positions[..., 1], atol=1e-9)


def test_forward_kinematics_by_products_keeps_quaternion_signs():
    skeleton, roots, quaternions = random_windows()
    global_quaternions, global_positions = forward_kinematics_quaternion(quaternions, roots, skeleton)
    global_matrices, positions = forward_kinematics(rotations.quaternion_to_matrix(quaternions), roots, skeleton)
    by_matrices = rotations.matrix_to_quaternion(global_matrices)
    np.testing.assert_allclose(global_positions, positions, atol=1e-9)
    np.testing.assert_allclose(np.abs((global_quaternions * by_matrices).sum(-1)), 1.0, atol=1e-9)
    # head = hips * spine * head, with its sign, not the w >= 0 representative
    head = rotations.quaternion_multiply(
        rotations.quaternion_multiply(quaternions[..., 0, :], quaternions[..., 1, :]), quaternions[..., 4, :]
    )
    np.testing.assert_allclose(global_quaternions[..., 4, :], head, atol=1e-12)
    assert np.any(global_quaternions[..., 0] < 0)


def write_lafan1_like_directory(directory, num_frames=(90, 120, 40), subjects=(1, 5, 5)):
    skeleton = make_skeleton()
    for clip, (frames, subject) in enumerate(zip(num_frames, subjects, strict=True)):
        _, roots, quaternions = random_windows(num_windows=1, window=frames, seed=clip)
        motion = Motion(skeleton, roots[0], quaternions[0], 1 / 30)
        write_bvh(directory / f"walk{clip + 1}_subject{subject}.bvh", motion)


def test_load_windows_cuts_and_prepares_every_clip_of_the_split(tmp_path):
    write_lafan1_like_directory(tmp_path)
    loaded = windows.load_windows(tmp_path, "test", 30, 25, cache_dir=tmp_path / "cache", progress=False)

    assert loaded.files == ("walk2_subject5.bvh", "walk3_subject5.bvh")
    # 120 frames: starts 0, 25, 50, 75 (75 + 30 < 120); 40 frames: start 0
    assert [loaded.source(i) for i in range(len(loaded))] == [
        ("walk2_subject5.bvh", 0),
        ("walk2_subject5.bvh", 25),
        ("walk2_subject5.bvh", 50),
        ("walk2_subject5.bvh", 75),
        ("walk3_subject5.bvh", 0),
    ]
    assert loaded.local_quaternions.shape == (5, 30, 5, 4)
    assert loaded.global_positions.shape == (5, 30, 5, 3)
    motion = read_bvh(tmp_path / "walk2_subject5.bvh")
    expected_roots, expected_quaternions = windows.prepare_windows(
        motion.root_positions[None, 50:80], motion.local_quaternions[None, 50:80]
    )
    np.testing.assert_allclose(loaded.root_positions[2], expected_roots[0])
    np.testing.assert_allclose(loaded.local_quaternions[2], expected_quaternions[0])


def test_cache_is_reused_and_invalidated_by_a_changed_file(tmp_path):
    write_lafan1_like_directory(tmp_path)
    cache = tmp_path / "cache"
    first = windows.load_windows(tmp_path, "train", 30, 10, cache_dir=cache, progress=False)
    [cache_file] = cache.glob("*.npz")
    second = windows.load_windows(tmp_path, "train", 30, 10, cache_dir=cache, progress=False)
    np.testing.assert_array_equal(second.local_quaternions, first.local_quaternions)
    assert second.skeleton.names == first.skeleton.names
    assert list(cache.glob("*.npz")) == [cache_file]

    changed = tmp_path / "walk1_subject1.bvh"
    os.utime(changed, ns=(changed.stat().st_atime_ns, changed.stat().st_mtime_ns + 10**9))
    windows.load_windows(tmp_path, "train", 30, 10, cache_dir=cache, progress=False)
    assert len(list(cache.glob("*.npz"))) == 2


def test_position_statistics_per_joint_and_axis():
    skeleton, roots, quaternions = random_windows()
    prepared = windows.MotionWindows(skeleton, roots, quaternions, ("a.bvh",), np.zeros(6, int), np.arange(6), 1 / 30)
    statistics = windows.PositionStatistics.of(prepared)
    positions = prepared.global_positions
    assert statistics.mean.shape == statistics.std.shape == (5, 3)
    np.testing.assert_allclose(statistics.mean[4, 1], positions[..., 4, 1].mean())
    np.testing.assert_allclose(statistics.std[2, 0], positions[..., 2, 0].std())


def test_missing_split_and_empty_directory_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no .bvh files"):
        windows.load_windows(tmp_path, "test", 65, 40, progress=False)
    write_lafan1_like_directory(tmp_path, num_frames=(90,), subjects=(1,))
    with pytest.raises(ValueError, match="no lafan1 files in the test split"):
        windows.load_windows(tmp_path, "test", 65, 40, cache_dir=tmp_path / "cache", progress=False)
    with pytest.raises(ValueError, match="at least 10 frames"):
        windows.load_windows(tmp_path, "train", 8, 4, cache_dir=tmp_path / "cache", progress=False)


@pytest.mark.real_data
def test_real_bandai_windows_face_plus_x(bandai_dir, tmp_path):
    for name in BANDAI_SUBSET:
        (tmp_path / name).symlink_to(bandai_dir / name)
    loaded = windows.load_windows(tmp_path, "test", 65, 40, cache_dir=tmp_path / "cache", progress=False)

    assert loaded.files == ("dataset-2_walk_normal_005.bvh", "dataset-2_walk_normal_010.bvh")
    assert loaded.skeleton.num_joints == 21 and loaded.skeleton.names[0] == "Hips"
    # 267 frames: starts 0..200; 240 frames: starts 0..160
    assert len(loaded) == 6 + 5
    facing_at_9 = facing(loaded.local_quaternions[:, 9, 0])
    np.testing.assert_allclose(facing_at_9[:, 2], 0.0, atol=1e-9)
    assert np.all(facing_at_9[:, 0] > 0)
    np.testing.assert_allclose(loaded.root_positions[..., [0, 2]].mean(axis=1), 0.0, atol=1e-9)
    # the local quaternions stay sign-continuous along time through the preparation
    assert np.all((loaded.local_quaternions[:, 1:] * loaded.local_quaternions[:, :-1]).sum(-1) >= 0)

    statistics = windows.l2p_statistics(tmp_path, cache_dir=tmp_path / "cache", progress=False)
    assert statistics.mean.shape == (21, 3) and np.all(statistics.std > 0)
    assert statistics.num_windows == 12 + 11  # train clips 001 (273 frames) and 002 (265 frames)


def test_clip_pack_reads_in_place_of_its_folder(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    write_lafan1_like_directory(data)
    pack = windows.write_clip_pack(data, tmp_path / "train.npz", "train", cache_dir=tmp_path / "cache", progress=False)
    from_folder = windows.load_windows(data, "train", 30, 10, cache_dir=tmp_path / "cache", progress=False)
    from_pack = windows.load_windows(pack, "train", 30, 10, progress=False)

    assert windows.dataset_of(pack) == "lafan1"
    assert from_pack.files == from_folder.files == ("walk1_subject1.bvh",)
    assert from_pack.skeleton.names == from_folder.skeleton.names
    # float16 rotations: within a few hundredths of a degree, and so is the turn to face +X
    np.testing.assert_allclose(from_pack.root_positions, from_folder.root_positions, atol=1e-2)
    np.testing.assert_allclose(np.linalg.norm(from_pack.local_quaternions, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(from_pack.local_quaternions, from_folder.local_quaternions, atol=1e-3)
    with pytest.raises(ValueError, match="a pack of the train split, not of the test split"):
        windows.load_windows(pack, "test", 30, 10, progress=False)
    (tmp_path / "other.npz").write_bytes(b"not a pack")
    with pytest.raises(ValueError, match="not a clip pack"):
        windows.load_windows(tmp_path / "other.npz", "train", 30, 10, progress=False)


def test_pack_command_writes_a_pack_and_refuses_an_empty_folder(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from motionmae_core.app.cli import main

    monkeypatch.setenv("MOTIONMAE_CACHE", str(tmp_path / "cache"))
    data = tmp_path / "data"
    data.mkdir()
    result = CliRunner().invoke(main, ["pack", str(data), str(tmp_path / "train.npz")])
    assert result.exit_code == 1 and "no .bvh files" in result.output
    write_lafan1_like_directory(data)
    result = CliRunner().invoke(main, ["pack", str(data), str(tmp_path / "test.npz"), "--split", "test"])
    assert result.exit_code == 0, result.output
    assert "the test split" in result.output
    assert windows.load_windows(tmp_path / "test.npz", "test", 30, 25, progress=False).files == (
        "walk2_subject5.bvh",
        "walk3_subject5.bvh",
    )


@pytest.mark.parametrize(
    ("name", "split"),
    [
        ("dataset-1_byebye_happy_001.bvh", "test"),
        ("dataset-1_kick_normal_001.bvh", "test"),
        ("dataset-1_walk-left_old_001.bvh", "test"),
        ("dataset-1_walk-right_old_001.bvh", "train"),
        ("dataset-1_bow_normal_001.bvh", "train"),
    ],
)
def test_bandai_namco_1_holds_whole_contents_out_for_its_test_split(name, split):
    assert windows.detect_dataset([name]) == "bandai1"
    assert windows.split_of(name, "bandai1") == split


@pytest.mark.real_data
def test_bandai_namco_1_reads_although_its_headers_differ_in_static_offsets(bandai1_dir, tmp_path):
    """Its files differ in the Hips offset, in End Sites and by 0.4 mm in one bone: one skeleton."""
    test = windows.load_windows(bandai1_dir, "test", 65, 40, cache_dir=tmp_path, progress=False)
    assert {windows._FILE_PATTERNS["bandai1"].match(name)["content"] for name in test.files} == set(
        windows.BANDAI_1_TEST_CONTENTS
    )
    assert len(test) > 50 and test.skeleton.num_joints == 21


def test_played_faster_keeps_each_clip_apart_and_samples_it_at_the_new_pace():
    skeleton = make_skeleton()
    _, roots, quaternions = random_windows(num_windows=1, window=21, seed=3)
    quaternions = rotations.remove_quaternion_sign_flips(quaternions[0])
    clips = windows.Clips(skeleton, ("a.bvh", "b.bvh"), np.array([11, 10]), roots[0], quaternions, frame_time=1 / 30)
    faster = windows.played_faster(clips, 2.0)
    # a clip of 11 frames at twice the pace: times 0, 2, ..., 10; one of 10 frames: 0, 2, ..., 8
    assert faster.lengths.tolist() == [6, 5]
    np.testing.assert_allclose(faster.root_positions[:6], roots[0, 0:11:2])
    np.testing.assert_allclose(faster.root_positions[6:], roots[0, 11:21:2])
    np.testing.assert_allclose(faster.local_quaternions[6:], quaternions[11:21:2], atol=1e-12)
    assert faster.frame_time == clips.frame_time and faster.files == clips.files

    half_pace = windows.played_faster(clips, 1.5)  # times 0, 1.5, ..., 9: between frames, halfway
    assert half_pace.lengths.tolist() == [7, 7]
    np.testing.assert_allclose(half_pace.root_positions[1], (roots[0, 1] + roots[0, 2]) / 2)
    np.testing.assert_allclose(np.linalg.norm(half_pace.local_quaternions, axis=-1), 1.0)
    with pytest.raises(ValueError, match="positive"):
        windows.played_faster(clips, 0.0)
