"""H36M-PRED (data, seeded test windows, MPJPE and Euler error), the BN2 prediction protocol, ``bench-h36m``."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from motionmae_core.app.cli import main
from motionmae_core.data import h36m, h36m_windows, windows
from motionmae_core.evaluation import bn2_prediction, prediction
from motionmae_core.motion import framing, rotations
from motionmae_core.motion.skeleton import Skeleton, forward_kinematics_quaternion

S5_MISSING = {"discussion_1", "discussion_2", "directions_1", "sittingdown_1", "waiting_1", "waiting_2"}
# Martinez et al. 2017, Table 1: zero-velocity Euler error at 80, 160, 320, 400 ms on the 8 SRNN test windows
MARTINEZ_ZERO_VELOCITY = {
    "walking": (0.39, 0.68, 0.99, 1.15),
    "eating": (0.27, 0.48, 0.73, 0.86),
    "smoking": (0.26, 0.48, 0.97, 0.95),
}


def write_sequence(path, frames, seed=0):
    """A Human3.6M-like file: smooth random exponential maps on the moving joints, zero elsewhere."""
    rng = np.random.default_rng(seed)
    sequence = np.zeros((frames, h36m.VALUES_PER_FRAME))
    time = np.arange(frames)[:, None] / 50.0
    for joint in h36m_windows.PREDICTION_JOINTS[1:]:
        columns = slice(3 + 3 * joint, 6 + 3 * joint)
        sequence[:, columns] = 0.3 * np.sin(2 * np.pi * rng.uniform(0.3, 1.5, 3) * time + rng.uniform(0, 6, 3))
    sequence[:, :3] = rng.normal(scale=5.0, size=(frames, 3))  # root deltas: zeroed by the protocol
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, sequence, delimiter=",", fmt="%.7f")
    return sequence


def random_quaternions(shape, seed=0):
    return rotations.normalize_quaternion(np.random.default_rng(seed).normal(size=shape + (4,)))


def test_prediction_skeleton_is_the_moving_subtree():
    skeleton = h36m_windows.prediction_skeleton()
    full = h36m.h36m_skeleton()
    assert skeleton.num_joints == 21 and skeleton.names[0] == "Hips"
    assert all(skeleton.parents[j] < j for j in range(1, skeleton.num_joints))
    local = random_quaternions((3, skeleton.num_joints))
    root = np.random.default_rng(1).normal(size=(3, 3))
    _, positions = forward_kinematics_quaternion(local, root, skeleton)
    _, full_positions = forward_kinematics_quaternion(h36m_windows.to_h36m_skeleton(local), root, full)
    np.testing.assert_allclose(positions, full_positions[:, h36m_windows.PREDICTION_JOINTS], atol=1e-9)


def test_mao_window_starts_alternate_draws_as_find_indices_256():
    starts = h36m_windows.mao_window_starts({1: 1500, 2: 1300})
    rng = np.random.RandomState(1234567890)
    expected = np.array([[rng.randint(16, 1500 - 150), rng.randint(16, 1300 - 150)] for _ in range(128)]) + 40
    np.testing.assert_array_equal(starts[1], expected[:, 0])
    np.testing.assert_array_equal(starts[2], expected[:, 1])
    again = h36m_windows.mao_window_starts({1: 1500, 2: 1300})
    assert all(np.array_equal(starts[sub], again[sub]) for sub in (1, 2))


def test_mao_window_starts_give_all_windows_to_the_only_subsequence():
    starts = h36m_windows.mao_window_starts({2: 900})
    assert len(starts[2]) == 256
    assert starts[2].min() >= 16 + 40 and starts[2].max() + 35 <= 900
    assert len(h36m_windows.mao_window_starts({1: 160, 2: 900})[1]) == 0  # too short to draw from
    assert len(h36m_windows.mao_window_starts({1: 160, 2: 900})[2]) == 256


def test_missing_files_are_reported_and_skipped(tmp_path, caplog):
    data_dir = tmp_path / "dataset"
    write_sequence(data_dir / "S5" / "walking_1.txt", 400)
    sequences, missing = h36m_windows.load_h36m_sequences(data_dir, ["S5"], cache_dir=tmp_path / "cache")
    assert list(sequences) == [("S5", "walking", 1)]
    assert sequences["S5", "walking", 1].shape == (200, 21, 4)
    assert len(missing) == 29 and data_dir / "S5" / "walking_2.txt" in missing
    assert "29 Human3.6M files missing" in caplog.text

    test_set = h36m_windows.load_h36m_test_set(data_dir, cache_dir=tmp_path / "cache")
    assert test_set.actions == ["walking"] and len(test_set.windows["walking"]) == 256
    assert "eating" in test_set.uncovered_actions and len(test_set.missing) == 29


def test_a_moving_static_joint_is_an_error_naming_the_file(tmp_path):
    path = tmp_path / "S1" / "walking_1.txt"
    sequence = write_sequence(path, 10)
    sequence[3, 3 + 3 * 5] = 0.1  # RightToeBase_Site
    np.savetxt(path, sequence, delimiter=",", fmt="%.7f")
    with pytest.raises(ValueError, match="walking_1.txt"):
        h36m_windows.load_h36m_sequences(tmp_path, ["S1"], cache_dir=tmp_path / "cache")


def test_training_windows_are_25hz_rootless_and_already_canonical(tmp_path):
    sequence = write_sequence(tmp_path / "S1" / "eating_2.txt", 301)
    cache = tmp_path / "cache"
    prepared = h36m_windows.load_h36m_windows(tmp_path, ["S1"], window=35, offset=10, cache_dir=cache)
    assert prepared.files == ("S1/eating_2",)
    np.testing.assert_array_equal(prepared.start_frame, windows.window_starts(151, 35, 10))
    assert prepared.local_quaternions.shape == (len(prepared.start_frame), 35, 21, 4)
    assert prepared.frame_time == pytest.approx(0.04)
    np.testing.assert_array_equal(prepared.root_positions, 0.0)
    identity = np.broadcast_to([1.0, 0.0, 0.0, 0.0], prepared.local_quaternions[..., 0, :].shape)
    np.testing.assert_array_equal(prepared.local_quaternions[..., 0, :], identity)
    offset, turn = framing.canonical_transform(prepared.root_positions, prepared.local_quaternions[..., 0, :], 9)
    np.testing.assert_array_equal(offset, 0.0)
    np.testing.assert_allclose(turn, identity[:, 0], atol=1e-12)
    # the second window's 5th frame is the 50 Hz file's frame 2 * (10 + 4), joint by joint
    knee = h36m_windows.PREDICTION_JOINTS.index(2)
    expected = rotations.axis_angle_to_quaternion(-np.round(sequence[28, 9:12], 7))
    np.testing.assert_allclose(np.abs(prepared.local_quaternions[1, 4, knee] @ expected), 1.0, atol=1e-9)
    cached = h36m_windows.load_h36m_windows(tmp_path, ["S1"], window=35, offset=10, cache_dir=cache)
    np.testing.assert_array_equal(cached.local_quaternions, prepared.local_quaternions)


def test_training_windows_can_take_the_odd_50hz_frames_too(tmp_path):
    sequence = write_sequence(tmp_path / "S1" / "eating_2.txt", 301)
    cache = tmp_path / "cache"
    both = h36m_windows.load_h36m_windows(tmp_path, ["S1"], 35, 10, cache_dir=cache, phases=(0, 1))
    even = h36m_windows.load_h36m_windows(tmp_path, ["S1"], 35, 10, cache_dir=cache)
    assert both.files == ("S1/eating_2@0", "S1/eating_2@1")
    np.testing.assert_array_equal(both.local_quaternions[: len(even.start_frame)], even.local_quaternions)
    odd = both.local_quaternions[len(even.start_frame) :]
    assert len(odd) == len(windows.window_starts(150, 35, 10))  # 301 frames: 151 even, 150 odd
    np.testing.assert_array_equal(both.file_index, np.repeat([0, 1], [len(even.start_frame), len(odd)]))
    # the odd phase's second window, 5th frame: the 50 Hz file's frame 2 * (10 + 4) + 1
    knee = h36m_windows.PREDICTION_JOINTS.index(2)
    expected = rotations.axis_angle_to_quaternion(-np.round(sequence[29, 9:12], 7))
    np.testing.assert_allclose(np.abs(odd[1, 4, knee] @ expected), 1.0, atol=1e-9)


def test_mpjpe_identical_is_zero_and_a_joint_offset_gives_its_share():
    positions = np.random.default_rng(0).normal(size=(4, 25, 32, 3))
    np.testing.assert_array_equal(prediction.mpjpe(positions, positions), 0.0)
    moved = positions.copy()
    moved[:, :, 3] += [3.0, 4.0, 0.0]  # RightFoot, one of the 22
    np.testing.assert_allclose(prediction.mpjpe(moved, positions), 5.0 / 22)
    moved[:, :, 0] += 100.0  # the root is not scored
    np.testing.assert_allclose(prediction.mpjpe(moved, positions), 5.0 / 22)


def test_mpjpe_of_a_forearm_turned_half_round():
    rest = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (1, 2, 32, 4)).copy()
    turned = rest.copy()
    turned[..., 18, :] = [0.0, 1.0, 0.0, 0.0]  # LeftForeArm, 180 degrees about x
    error = prediction.mpjpe(prediction.h36m_joint_positions(turned), prediction.h36m_joint_positions(rest))
    # at rest the offsets are world vectors; a half turn about x moves v by 2 * |(v_y, v_z)|
    hand, thumb_site, wrist_end = 251.733451, np.hypot(251.733451, 99.999627), 251.733451 + 100.000188
    np.testing.assert_allclose(error, 2 * (hand + thumb_site + wrist_end) / 22)


def martinez_rotmat2euler(matrix):
    """rotmat2euler of Martinez et al.'s data_utils (the non-degenerate branch)."""
    e2 = -np.arcsin(matrix[0, 2])
    e1 = np.arctan2(matrix[1, 2] / np.cos(e2), matrix[2, 2] / np.cos(e2))
    e3 = np.arctan2(matrix[0, 1] / np.cos(e2), matrix[0, 0] / np.cos(e2))
    return np.array([e1, e2, e3])


def martinez_expmap2rotmat(r):
    theta = np.linalg.norm(r)
    axis = r / (theta + np.finfo(np.float32).eps)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * cross + (1 - np.cos(theta)) * cross @ cross


def test_euler_angles_are_martinez_angles_of_the_exponential_map():
    expmaps = np.random.default_rng(2).uniform(-1.2, 1.2, size=(5, 32, 3))
    quaternions = rotations.axis_angle_to_quaternion(-expmaps)  # h36m's convention
    angles = prediction.martinez_euler_angles(quaternions)
    expected = np.array([[martinez_rotmat2euler(martinez_expmap2rotmat(r)) for r in frame] for frame in expmaps])
    expected[:, 0] = 0.0
    np.testing.assert_allclose(angles, expected, atol=1e-6)


def test_euler_error_identical_is_zero_and_a_known_angle_offset():
    angles = np.linspace(0.1, 0.6, 25)
    true = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (2, 25, 32, 4)).copy()
    true[:, :, 2] = rotations.axis_angle_to_quaternion(angles[:, None] * [1.0, 0.0, 0.0])  # RightLeg about x
    predicted = true.copy()
    predicted[:, :, 2] = rotations.axis_angle_to_quaternion((angles[:, None] + 0.2) * [1.0, 0.0, 0.0])
    true_angles = prediction.martinez_euler_angles(true)
    np.testing.assert_array_equal(prediction.euler_mae(true_angles, true_angles), 0.0)
    # only the varying dimension counts: the other 95 are constant in the ground truth
    predicted_angles = prediction.martinez_euler_angles(predicted)
    np.testing.assert_allclose(prediction.euler_mae(predicted_angles, true_angles), 0.2, atol=1e-12)


def moving_windows(num_windows=3, window=65, speed=(0.3, 0.0, 0.4)):
    """A still pose carried along at constant speed, and a turned root."""
    skeleton = Skeleton(names=("Hips", "Spine", "Arm"), parents=[-1, 0, 1], offsets=[[0, 0, 0], [0, 10, 0], [4, 0, 0]])
    local = np.broadcast_to(random_quaternions((1, 1, 3)), (num_windows, window, 3, 4)).copy()
    roots = 7.0 + np.arange(window)[None, :, None] * np.array(speed)
    roots = np.broadcast_to(roots, (num_windows, window, 3)).copy()
    return windows.MotionWindows(
        skeleton, roots, local, ("a.bvh",), np.zeros(num_windows, int), np.zeros(3, int), 1 / 30
    )


def test_bn2_prediction_zero_velocity_error_grows_with_the_distance_travelled():
    scores = bn2_prediction.evaluate_bn2_prediction(moving_windows(), prediction.baseline_methods(), progress=False)
    for n in bn2_prediction.BN2_PREDICTED_FRAMES:
        assert scores["zero_velocity"]["mpjpe"][str(n)] == pytest.approx(0.5 * n)


def test_bn2_prediction_hides_the_future_and_where_it_goes():
    seen = {}

    def spy(root_positions, local_quaternions, known, skeleton):
        seen.update(roots=root_positions.copy(), quaternions=local_quaternions.copy(), known=known.copy())
        return root_positions, local_quaternions

    bn2_prediction.evaluate_bn2_prediction(moving_windows(), {"spy": spy}, progress=False)
    assert seen["known"][:, :10].all() and not seen["known"][:, 10:].any()
    np.testing.assert_array_equal(seen["roots"][:, 10:], 0.0)
    np.testing.assert_array_equal(seen["quaternions"][:, 10:], np.broadcast_to([1.0, 0, 0, 0], (3, 55, 3, 4)))
    # centred on the known frames: the mean over the window would give away the direction of travel
    np.testing.assert_allclose(seen["roots"][:, :10, [0, 2]].mean(axis=1), 0.0, atol=1e-12)


def test_bench_h36m_prints_the_table_and_writes_the_bench_json(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONMAE_CACHE", str(tmp_path / "cache"))
    write_sequence(tmp_path / "dataset" / "S5" / "walking_1.txt", 400)
    write_sequence(tmp_path / "dataset" / "S5" / "walking_2.txt", 500, seed=1)
    group = main
    out = tmp_path / "scores.json"
    result = CliRunner().invoke(group, ["bench-h36m", "--data", str(tmp_path / "dataset"), "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "windows per action: 256" in result.output and "not covered: eating" in result.output
    assert "S5/eating_1.txt" in result.output  # listed among the missing files
    scores = json.loads(out.read_text())
    assert list(scores) == ["zero_velocity"]
    assert set(scores["zero_velocity"]) == {"mpjpe", "euler_mae", "per_action"}
    assert list(scores["zero_velocity"]["mpjpe"]) == ["80", "160", "320", "400", "560", "1000"]
    assert scores["zero_velocity"]["per_action"]["walking"]["mpjpe"] == scores["zero_velocity"]["mpjpe"]

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    failed = CliRunner().invoke(group, ["bench-h36m", "--data", str(tmp_path / "dataset"), "--checkpoint", str(junk)])
    assert failed.exit_code != 0 and "junk.pt: not a readable MotionMAE checkpoint" in failed.output

    # the validation subject, for choosing between models; it has no file here, which is said plainly
    failed = CliRunner().invoke(group, ["bench-h36m", "--data", str(tmp_path / "dataset"), "--subject", "S11"])
    assert failed.exit_code != 0 and "no S11 file to score on" in failed.output
    write_sequence(tmp_path / "dataset" / "S11" / "walking_1.txt", 400)
    scored = CliRunner().invoke(group, ["bench-h36m", "--data", str(tmp_path / "dataset"), "--subject", "S11"])
    assert scored.exit_code == 0, scored.output
    assert "test S5; scored on S11" in scored.output and "windows per action: 256" in scored.output


@pytest.fixture(scope="module")
def s5_test_set(h36m_dir, tmp_path_factory):
    return h36m_windows.load_h36m_test_set(h36m_dir, cache_dir=tmp_path_factory.mktemp("cache"))


@pytest.mark.real_data
def test_s5_test_windows_cover_the_existing_actions(s5_test_set, h36m_dir, tmp_path):
    assert s5_test_set.uncovered_actions == ["discussion", "waiting"]
    assert {path.stem for path in s5_test_set.missing} == S5_MISSING
    assert all(len(w) == 256 for w in s5_test_set.windows.values())
    assert s5_test_set.windows["directions"].files == ("S5/directions_2",)
    assert s5_test_set.windows["walking"].files == ("S5/walking_1", "S5/walking_2")
    assert np.bincount(s5_test_set.windows["walking"].file_index).tolist() == [128, 128]
    h36m_windows.load_h36m_test_set(h36m_dir, cache_dir=tmp_path)
    again = h36m_windows.load_h36m_test_set(h36m_dir, cache_dir=tmp_path)  # from the cache
    for action, prepared in s5_test_set.windows.items():
        np.testing.assert_array_equal(again.windows[action].start_frame, prepared.start_frame)
        np.testing.assert_array_equal(again.windows[action].local_quaternions, prepared.local_quaternions)


@pytest.mark.real_data
def test_zero_velocity_euler_error_matches_martinez_on_the_srnn_windows(s5_test_set):
    """The first 4 draws per sub-sequence are the 8 SRNN windows of Martinez et al.: same seed, same draws."""
    for action, published in MARTINEZ_ZERO_VELOCITY.items():
        prepared = s5_test_set.windows[action]
        srnn = np.concatenate([np.flatnonzero(prepared.file_index == f)[:4] for f in (0, 1)])
        local = prepared.local_quaternions[srnn]
        true = h36m_windows.to_h36m_skeleton(local[:, 10:])
        held = h36m_windows.to_h36m_skeleton(np.repeat(local[:, 9:10], 25, axis=1))
        error = prediction.euler_mae(prediction.martinez_euler_angles(held), prediction.martinez_euler_angles(true))
        np.testing.assert_allclose(error[[1, 3, 7, 9]], published, atol=0.005 + 1e-9)


@pytest.mark.real_data
def test_zero_velocity_on_two_actions_grows_with_the_horizon(s5_test_set):
    two = h36m_windows.H36MTestSet(
        s5_test_set.data_dir,
        "S5",
        s5_test_set.seed,
        {action: s5_test_set.windows[action] for action in ("walking", "eating")},
        s5_test_set.missing,
    )
    result = prediction.H36MResult(two, prediction.evaluate_h36m(two, prediction.baseline_methods(), progress=False))
    for action in ("walking", "eating"):
        for metric in prediction.METRICS:
            values = [result.per_action["zero_velocity"][action][metric][str(ms)] for ms in (80, 160, 320, 400, 560)]
            assert np.all(np.isfinite(values)) and np.all(np.diff(values) > 0), (action, metric, values)
    mpjpe = result.scores["zero_velocity"]["mpjpe"]
    assert 10.0 < mpjpe["80"] < 50.0 and 100.0 < mpjpe["1000"] < 250.0
    table = prediction.format_h36m_table(result)
    assert "walking" in table and "mean" in table and "seed 1234567890" in table
