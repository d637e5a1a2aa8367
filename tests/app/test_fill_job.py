"""The main job: key specs, the filled take on disk, the built-in example."""

import numpy as np
import pytest
from click.testing import CliRunner

from motionmae_core.app import example, fill_job
from motionmae_core.app.cli import main
from motionmae_core.motion import rotations
from motionmae_core.motion.bvh import read_bvh

TEST_CLIP = "dataset-2_raise-up-right-hand_normal_005.bvh"


def test_key_specs():
    assert np.flatnonzero(fill_job.known_frames_from_spec("every:10", 25)).tolist() == [0, 10, 20, 24]
    gap = fill_job.known_frames_from_spec("gap:5-9", 12)
    assert np.flatnonzero(~gap).tolist() == [5, 6, 7, 8, 9]
    assert np.flatnonzero(fill_job.known_frames_from_spec("predict:3", 6)).tolist() == [0, 1, 2]
    assert np.flatnonzero(fill_job.known_frames_from_spec("0,4,7", 8)).tolist() == [0, 4, 7]
    for bad in ("every:0", "gap:0-3", "gap:3-11", "predict:12", "0,12", "sometimes"):
        with pytest.raises(ValueError):
            fill_job.known_frames_from_spec(bad, 12)


@pytest.mark.real_data
def test_fill_job_writes_a_take_that_keeps_its_keys(bandai_dir, tmp_path):
    motion = fill_job.load_take(bandai_dir / TEST_CLIP)
    known_frames = fill_job.known_frames_from_spec("every:10", motion.num_frames)
    result = fill_job.run_fill_job(motion, known_frames, "interpolation", tmp_path, label="interpolation")
    assert result.png.stat().st_size > 10_000
    assert result.filled_frames == int((~known_frames).sum())
    written = read_bvh(result.bvh)
    assert written.num_frames == motion.num_frames
    dots = np.abs((written.local_quaternions[known_frames] * motion.local_quaternions[known_frames]).sum(-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)
    np.testing.assert_allclose(written.root_positions[known_frames], motion.root_positions[known_frames], atol=1e-5)
    assert not list(tmp_path.glob(".*partial"))


@pytest.mark.real_data
def test_fill_command_on_a_take(bandai_dir, tmp_path):
    result = CliRunner().invoke(
        main, ["fill", str(bandai_dir / TEST_CLIP), "--keys", "gap:20-50", "--interpolation", "-o", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert "filled 31 of" in result.output
    assert (tmp_path / f"{TEST_CLIP[:-4]}_filled.bvh").is_file()
    assert (tmp_path / f"{TEST_CLIP[:-4]}_filled.png").is_file()


def test_fill_command_refuses_bad_input_clearly(tmp_path):
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips\n{\n")
    result = CliRunner().invoke(main, ["fill", str(broken), "--interpolation", "-o", str(tmp_path / "out")])
    assert result.exit_code != 0 and "broken.bvh" in result.output
    assert not (tmp_path / "out").exists()
    result = CliRunner().invoke(main, ["fill", "--interpolation", "-o", str(tmp_path / "out")])
    assert result.exit_code != 0 and "needs a model" in result.output


@pytest.mark.real_data
def test_example_keys_a_wave_on_the_model_skeleton(bandai_dir):
    clip = read_bvh(bandai_dir / "dataset-2_walk_normal_005.bvh")
    # a stand-in neutral pose: the clip's mean local rotation per joint
    neutral = rotations.rotation_6d_to_matrix(rotations.quaternion_to_rotation_6d(clip.local_quaternions).mean(0))
    motion, known = example.example_motion(clip.skeleton, neutral, root_height=90.0)
    assert np.flatnonzero(known).tolist() == list(example.KEY_FRAMES)
    hand = clip.skeleton.index("Hand_R")
    heights = motion.global_positions()[:, hand, 1]
    assert heights[18] > heights[0] + 40  # the arm is raised at the second key
    assert heights[71] == pytest.approx(heights[0], abs=1e-6)
