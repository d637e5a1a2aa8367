"""The rig benchmark (blender_addon/rig_benchmark.py) on one small third-party clip, keys every 10th frame:
the rows, their numbers and the printed table."""

import json
import math

import numpy as np
import pytest

import build_addon

CLIP = "mixamo/mixamo_bvhpython_test_freebvh.bvh"  # Mixamo BVH, 55 bones, 69 frames at 30 fps
FRAMES = 61


def test_the_benchmark_is_not_shipped():
    assert "rig_benchmark.py" not in build_addon.extension_files()


@pytest.fixture(scope="module")
def rows(bpy_module, data_cache):
    import blender_addon
    from blender_addon import fill, rig_benchmark

    path = data_cache / "rigs-dev" / CLIP
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    blender_addon.register()
    try:
        model = fill.resolve_method("")
        if isinstance(model, str):
            pytest.skip("this checkout ships no weights (motionmae_core/weights/*.npz)")
        clip = rig_benchmark.Clip(path.stem, path)
        rows, skipped = rig_benchmark.run_clip(clip, [10], ("model", "interpolation"), model, FRAMES)
    finally:
        blender_addon.unregister()
    assert skipped is None
    return rows


@pytest.mark.blender
@pytest.mark.real_data
def test_one_row_with_finite_metrics_for_every_method(rows):
    from blender_addon import rig_benchmark

    (row,) = rows
    assert row.k == 10 and len(row.frames) == FRAMES and row.fps == pytest.approx(30.0, abs=1e-3)
    assert row.rig.bone_set == "mapped" and len(row.rig.bones) == 21  # the model's joints, found by name
    assert row.rig.bones[row.rig.hips] == "mixamorig:Hips"
    assert row.rig.hip_height > 0
    assert set(row.results) == set(rig_benchmark.METHODS)
    for method, result in row.results.items():
        assert "refused" not in result, result
        assert all(math.isfinite(value) for value in result.values()), method
    for method in rig_benchmark.FILL_METHODS["both"]:
        assert row.results[method]["seconds"] > 0.0  # how long the animator waits for Fill Gaps
    assert all(math.isfinite(value) for value in row.ground_truth.values())


@pytest.mark.blender
@pytest.mark.real_data
def test_every_method_keeps_the_keys_and_bezier_misses_the_frames_between(rows):
    (row,) = rows
    np.testing.assert_array_equal(row.frames[row.keyed] - row.frames[0], np.arange(0, FRAMES, 10))
    for method, errors in row.frame_errors.items():
        np.testing.assert_array_equal(errors[row.keyed], 0.0, err_msg=method)
    assert np.all(row.frame_errors["bezier"][~row.keyed] > 0.0)
    assert row.results["bezier"]["error"] == pytest.approx(row.frame_errors["bezier"][~row.keyed].mean())


@pytest.mark.blender
@pytest.mark.real_data
def test_table_summary_and_json(rows):
    from blender_addon import rig_benchmark

    header, rule, line = rig_benchmark.format_table(rows).splitlines()
    titles = [title for _, title in rig_benchmark.COLUMNS]
    assert [title.strip() for title in header.split("  ") if title.strip()] == titles
    assert set(rule) == {"-", " "}
    cells = line.split()
    assert cells[:2] == [rows[0].clip.label, "10"]
    assert all(cell != "-" for cell in cells[3:10])  # every error and ratio has a number

    result = json.loads(json.dumps(rig_benchmark.benchmark_json(rows, [10], {}, {"k": [10]})))
    (entry,) = result["rows"]
    assert entry["k"] == 10 and entry["frames"] == FRAMES and entry["key_frames"] == 7
    assert entry["ratios"]["model/bezier"] == pytest.approx(entry["model"]["error"] / entry["bezier"]["error"])
    assert result["summary"]["10"]["median_model_over_bezier"] == pytest.approx(entry["ratios"]["model/bezier"])
    assert "k=10: median model/bezier" in rig_benchmark.format_summary(result["summary"])


def _turning_about_z(angles_degrees) -> np.ndarray:
    """(T, 1, 3, 3) one bone's rotations about z."""
    radians = np.radians(np.asarray(angles_degrees, dtype=float))
    cos, sin, zero, one = np.cos(radians), np.sin(radians), np.zeros_like(radians), np.ones_like(radians)
    return np.stack(
        [np.stack([cos, -sin, zero], -1), np.stack([sin, cos, zero], -1), np.stack([zero, zero, one], -1)], -2
    )[:, None]


@pytest.mark.blender
def test_new_turns_are_those_in_a_gap_where_the_truth_turns_no_such_way(bpy_module):
    """The mocap flips a bone by 170 degrees from frame 12 to 13, in the gap between keys on frames 10 and
        20: a fill spreading that flip over four frames turns the bone four times by over 30 degrees, none of
        them new; a turn of 40 degrees in the next gap, where the mocap holds still, is one new turn, 40 degrees
    beyond the mocap's largest turn there."""
    from blender_addon import rig_benchmark

    frames = 31
    keyed = np.isin(np.arange(frames), [0, 10, 20, 30])
    positions = np.zeros((frames, 1, 3))
    truth_angles = np.where(np.arange(frames) >= 13, 170.0, 0.0)
    truth = rig_benchmark.Pose(positions, _turning_about_z(truth_angles))
    spread = np.clip((np.arange(frames) - 11) * 42.5, 0.0, 170.0)
    spread_and_jump = np.where(np.arange(frames) >= 25, spread + 40.0, spread)
    for angles, turns, new in ((truth_angles, 1, (0, 0.0)), (spread, 4, (0, 0.0)), (spread_and_jump, 5, (1, 40.0))):
        pose = rig_benchmark.Pose(positions, _turning_about_z(angles))
        assert int(rig_benchmark.one_frame_turns(pose).sum()) == turns
        count, excess = rig_benchmark.new_turns(pose, truth, keyed)
        assert (count, excess) == pytest.approx(new, abs=1e-6)


@pytest.mark.blender
@pytest.mark.real_data
def test_the_twisted_variant_holds_the_same_motion_in_other_twists(bpy_module, bandai_dir):
    """The Bandai-Namco walk with its upper arms and thighs twisted about their own axes and their children
    turned back: every bone's head where it was on every frame, only the twisted bones turned, by the twist."""
    import blender_addon
    from blender_addon import fill, keys, rig_benchmark

    path = bandai_dir / "dataset-2_walk_normal_005.bvh"
    blender_addon.register()
    try:
        model = fill.resolve_method("")
        poses, turned = {}, None
        for variant in ("imported", "twisted"):
            clip = rig_benchmark.Clip("walk_normal_005", path, variant)
            armature = rig_benchmark.import_clip(clip)
            fcurves = keys.action_fcurves(armature)
            first, last = 1, 40
            rig_benchmark.key_every_frame(fcurves, first, last)
            armature = rig_benchmark.make_variant(clip, armature, keys.action_fcurves(armature), first, last)
            rig = rig_benchmark.scored_rig(armature, None if isinstance(model, str) else model)
            frames = np.arange(first, last + 1)
            poses[variant] = rig_benchmark.evaluate_pose(armature, armature.animation_data.action, frames, rig)
            turned = [rig.bones.index(name) for name in rig_benchmark.TWISTED_BONES]
    finally:
        blender_addon.unregister()
    imported, twisted = poses["imported"], poses["twisted"]
    np.testing.assert_allclose(twisted.positions, imported.positions, atol=1e-3)  # scene units of the BVH: cm
    relative = np.einsum("tbji,tbjk->tbik", imported.rotations, twisted.rotations)
    degrees = np.degrees(np.arccos(np.clip((np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)))
    np.testing.assert_allclose(degrees[:, turned], rig_benchmark.TWIST_DEGREES, atol=0.01)
    assert np.delete(degrees, turned, axis=1).max() < 0.01
