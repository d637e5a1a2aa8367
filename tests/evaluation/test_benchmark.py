"""The BN2-MIB / BN2-KEYS runner and the ``motionmae bench`` command."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from motionmae_core.app.cli import main
from motionmae_core.data import windows
from motionmae_core.evaluation import benchmark
from motionmae_core.motion import baselines, rotations
from motionmae_core.motion.skeleton import Skeleton

BANDAI_SUBSET = [f"dataset-2_walk_normal_{number:03d}.bvh" for number in (1, 2, 3, 5, 10)]


def linear_windows(num_windows=4, window=65):
    """Root moving at constant speed, every joint turning at constant angular speed:
    interpolation between any two keys is exact."""
    rng = np.random.default_rng(0)
    skeleton = Skeleton(names=("Hips", "Spine", "Arm"), parents=[-1, 0, 1], offsets=[[0, 0, 0], [0, 10, 0], [4, 0, 0]])
    frames = np.arange(window)[None, :, None, None]
    axes = rotations.normalize_quaternion(rng.normal(size=(num_windows, 1, 3, 4)))[..., 1:]
    angles = 0.5 + 0.02 * frames * rng.uniform(0.5, 1.0, size=(num_windows, 1, 3, 1))
    quaternions = rotations.axis_angle_to_quaternion(axes * angles)
    velocities = rng.normal(size=(num_windows, 1, 3))
    roots = rng.normal(size=(num_windows, 1, 3)) + np.arange(window)[None, :, None] * velocities
    return windows.MotionWindows(
        skeleton, roots, quaternions, ("clip.bvh",), np.zeros(num_windows, int), 40 * np.arange(num_windows), 1 / 30
    )


def statistics_of(prepared):
    return windows.PositionStatistics.of(prepared)


def test_in_betweening_tasks_know_the_context_and_the_target():
    tasks = benchmark.in_betweening_tasks()
    assert [task.label for task in tasks] == ["5", "15", "30", "45"]
    task = tasks[1]
    assert task.num_frames == 10 + 15 + 1
    np.testing.assert_array_equal(np.flatnonzero(task.known_frames), list(range(10)) + [25])


def test_keyframe_tasks_know_every_kth_frame_and_the_last():
    tasks = benchmark.keyframe_tasks()
    assert [task.label for task in tasks] == ["5", "10", "20"]
    np.testing.assert_array_equal(np.flatnonzero(tasks[2].known_frames), [0, 20, 40, 60, 64])
    assert all(task.num_frames == 65 for task in tasks)


def test_interpolation_is_exact_on_linear_motion_and_zero_velocity_is_not():
    prepared = linear_windows()
    scores = benchmark.evaluate(
        prepared, statistics_of(prepared), benchmark.baseline_methods(), benchmark.in_betweening_tasks(), progress=False
    )
    assert set(scores) == {"zero_velocity", "interpolation"}
    for metric in benchmark.METRICS:
        assert list(scores["interpolation"][metric]) == ["5", "15", "30", "45"]
        for length in ("5", "15", "30", "45"):
            assert scores["interpolation"][metric][length] == pytest.approx(0.0, abs=1e-9)
    assert all(scores["zero_velocity"]["l2q"][length] > 0.01 for length in ("5", "15", "30", "45"))
    assert scores["zero_velocity"]["l2p"]["45"] > scores["zero_velocity"]["l2p"]["5"] > 0


def test_methods_see_only_the_known_frames_and_any_batch_split_gives_the_same_scores():
    prepared = linear_windows(num_windows=5)
    seen = []

    def recording_zero_velocity(root_positions, local_quaternions, known, skeleton):
        seen.append((root_positions, local_quaternions, known))
        return benchmark.baseline_methods()["zero_velocity"](root_positions, local_quaternions, known, skeleton)

    tasks = benchmark.keyframe_tasks()
    statistics = statistics_of(prepared)
    methods = {"m": recording_zero_velocity}
    batched = benchmark.evaluate(prepared, statistics, methods, tasks, batch_size=2, progress=False)
    for root_positions, local_quaternions, known in seen:
        assert root_positions.shape[0] <= 2 and known.shape == local_quaternions.shape[:-1]
        np.testing.assert_array_equal(root_positions[~known[..., 0]], 0.0)
        assert np.all(local_quaternions[~known] == [1.0, 0.0, 0.0, 0.0])
    whole = benchmark.evaluate(prepared, statistics, methods, tasks, progress=False)
    for metric in benchmark.METRICS:
        assert whole["m"][metric] == pytest.approx(batched["m"][metric], rel=1e-12)
        assert min(whole["m"][metric].values()) > 0


class EchoModel:
    """Hands back what the engine gives it: the engine's first guess (a cubic between keys)."""

    window_length = 65

    def __init__(self, skeleton):
        self.skeleton = skeleton

    def complete(self, root_positions, local_quaternions, known):
        return root_positions.copy(), local_quaternions.copy()


def test_a_model_is_scored_through_the_engine():
    prepared = linear_windows()
    rng = np.random.default_rng(5)
    wobble = rotations.axis_angle_to_quaternion(rng.normal(scale=0.05, size=(4, 65, 3, 3)))
    prepared.local_quaternions = rotations.quaternion_multiply(prepared.local_quaternions, wobble)
    methods = {
        "echo": benchmark.engine_method(EchoModel(prepared.skeleton)),
        "first_guess": lambda root, quaternions, known, skeleton: baselines.first_guess(root, quaternions, known),
    }
    scores = benchmark.evaluate(
        prepared, statistics_of(prepared), methods, benchmark.in_betweening_tasks((5, 30)), progress=False
    )
    for metric in benchmark.METRICS:
        assert scores["echo"][metric] == pytest.approx(scores["first_guess"][metric], rel=1e-9)
        assert scores["first_guess"][metric]["30"] > 0


def test_a_method_returning_the_wrong_shape_is_named():
    prepared = linear_windows()

    def broken(root_positions, local_quaternions, known, skeleton):
        return root_positions[:, :-1], local_quaternions

    with pytest.raises(ValueError, match="method 'broken' returned shapes"):
        benchmark.evaluate(
            prepared, statistics_of(prepared), {"broken": broken}, benchmark.in_betweening_tasks(), progress=False
        )


@pytest.fixture
def bandai_subset(bandai_dir, tmp_path, monkeypatch):
    """Three train and two test clips of real Bandai-Namco-2 data, cached in tmp_path."""
    data = tmp_path / "data"
    data.mkdir()
    for name in BANDAI_SUBSET:
        (data / name).symlink_to(bandai_dir / name)
    monkeypatch.setenv("MOTIONMAE_CACHE", str(tmp_path / "cache"))
    return data


@pytest.mark.real_data
def test_in_betweening_on_real_clips(bandai_subset):
    result = benchmark.run_benchmark(bandai_subset, "mib", progress=False)
    assert result.num_windows == 6 + 5 and result.dataset == "bandai"
    values = [v for method in result.scores.values() for metric in method.values() for v in metric.values()]
    assert len(values) == 2 * 3 * 4 and np.all(np.isfinite(values))
    interpolation, zero_velocity = result.scores["interpolation"], result.scores["zero_velocity"]
    # (NPSS can favour holding a walk's pose over smoothing it on a handful of windows; not asserted)
    for metric in ("l2q", "l2p"):
        assert interpolation[metric]["30"] < zero_velocity[metric]["30"]
    table = benchmark.format_table(result)
    assert str(bandai_subset) in table and "11 windows" in table and "BN2-MIB" in table


@pytest.mark.real_data
def test_bench_command_writes_the_json_contract(bandai_subset, tmp_path):
    out = tmp_path / "scores.json"
    run = CliRunner().invoke(main, ["bench", "--data", str(bandai_subset), "--json", str(out)])
    assert run.exit_code == 0, run.output
    assert "BN2-MIB" in run.output and "zero_velocity" in run.output

    scores = json.loads(out.read_text())
    assert set(scores) == {"zero_velocity", "interpolation"}
    for metrics in scores.values():
        assert set(metrics) == {"l2q", "l2p", "npss"}
        for lengths in metrics.values():
            assert list(lengths) == ["5", "15", "30", "45"]
            assert all(isinstance(value, float) for value in lengths.values())

    keys = CliRunner().invoke(main, ["bench", "--data", str(bandai_subset), "--protocol", "keys", "--json", str(out)])
    assert keys.exit_code == 0, keys.output
    assert list(json.loads(out.read_text())["interpolation"]["l2q"]) == ["5", "10", "20"]


def test_bench_command_errors_are_clear(tmp_path):
    (tmp_path / "model.pt").write_bytes(b"")
    run = CliRunner().invoke(main, ["bench", "--data", str(tmp_path), "--checkpoint", str(tmp_path / "model.pt")])
    assert run.exit_code != 0
    assert "model.pt" in run.output + str(run.exception)
    empty = CliRunner().invoke(main, ["bench", "--data", str(tmp_path)])
    assert empty.exit_code != 0 and "no .bvh files" in empty.output


def test_the_compact_l2p_table_gives_each_value_and_its_ratio_to_interpolation():
    scores = {
        "interpolation": {"l2p": {5: 2.0, 15: 4.0}},
        "model": {"l2p": {5: 1.0, 15: 3.0}},
    }
    header, *rows = benchmark.format_l2p_over_reference(scores, ["interpolation", "model"], "mib").split("\n")
    assert header.split() == ["n=5", "n=15"]
    assert rows[0].split() == ["interpolation", "2.000", "(1.00x)", "4.000", "(1.00x)"]
    assert rows[1].split() == ["model", "1.000", "(0.50x)", "3.000", "(0.75x)"]
