"""The headless batch command on a BVH file and on a .blend file: results saved, inputs untouched.

It runs the shipped model by default (the clip's bones are the model's joints,
or map to them through the bone map saved in the file) and interpolation with
``--interpolation``.
"""

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.real_data]

CLIP = "dataset-2_walk_normal_005.bvh"  # test split, 267 frames


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def hips_keys(bpy, armature_name):
    """Frames and keyframe types of the Hips' first rotation channel in the open file."""
    from blender_addon import keys

    armature = bpy.data.objects[armature_name]
    points = (
        keys.bone_channels(keys.action_fcurves(armature), armature.pose.bones["Hips"], "rotation_euler")
        .fcurves[0]
        .keyframe_points
    )
    return [point.co[0] for point in points], [point.type for point in points]


@pytest.fixture
def clip_path(bandai_dir):
    path = bandai_dir / CLIP
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return path


def run_batch(tmp_path, *arguments):
    """The command as a user runs it: its own Blender process, the add-on not enabled."""
    return subprocess.run(
        [sys.executable, "-m", "blender_addon.batch", *map(str, arguments)],
        env={**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "blender-user")},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_batch_command_fills_a_bvh_take(bpy_module, clip_path, tmp_path):
    """The shipped model fills a BVH take thinned to every 10th frame."""
    output = tmp_path / "out" / "take.blend"
    output.parent.mkdir()
    before = digest(clip_path)
    result = run_batch(tmp_path, "fill", clip_path, "-o", output, "--keys-every", "10")
    assert result.returncode == 0, result.stderr
    assert "Filled 26 gaps, 234 frames on 21 bones" in result.stdout
    assert digest(clip_path) == before
    assert [path.name for path in output.parent.iterdir()] == ["take.blend"]  # no temporary file left behind

    bpy_module.ops.wm.open_mainfile(filepath=str(output))
    frames, types = hips_keys(bpy_module, clip_path.stem)  # the importer keeps the BVH's ZXY Euler order
    assert frames == [float(frame) for frame in range(1, 262)]
    assert [frame for frame, kind in zip(frames, types, strict=True) if kind == "KEYFRAME"] == list(range(1, 262, 10))


@pytest.fixture
def blocked_blend(empty_blend, clip_path, tmp_path):
    """A .blend with the clip's first 101 frames blocked out as keys on every 10th frame."""
    import addon_utils

    from blender_addon import keys

    bpy = empty_blend
    addon_utils.enable("io_anim_bvh")
    bpy.ops.import_anim.bvh(filepath=str(clip_path), update_scene_fps=True)
    keys.keep_keys(keys.action_fcurves(bpy.context.object), np.arange(1, 102, 10), keys.KeyStyle())
    path = tmp_path / "blocking.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def test_batch_fill_and_predict_on_a_blend(bpy_module, blocked_blend, clip_path, capsys):
    """The shipped model, through ``batch.main`` in this process: fill to a new file, predict in place."""
    from blender_addon import batch

    bpy, folder, name = bpy_module, blocked_blend.parent, clip_path.stem
    before = digest(blocked_blend)
    assert batch.main(["fill", str(blocked_blend), "-o", str(folder / "filled.blend"), "--armature", name]) == 0
    assert digest(blocked_blend) == before
    bpy.ops.wm.open_mainfile(filepath=str(folder / "filled.blend"))
    assert hips_keys(bpy, name)[0] == [float(frame) for frame in range(1, 102)]

    assert batch.main(["fill", str(blocked_blend), "-o", str(blocked_blend)]) == 1
    assert "is the input file; pass --in-place" in capsys.readouterr().err
    assert batch.main(["fill", str(blocked_blend), "-o", str(folder / "x.blend"), "--armature", "Nobody"]) == 1
    assert f"No armature named 'Nobody' (armatures in the file: {name})" in capsys.readouterr().err
    assert digest(blocked_blend) == before and not (folder / "x.blend").exists()

    assert batch.main(["predict", str(blocked_blend), "--in-place", "--frames", "10", "--key-step", "5"]) == 0
    assert "Predicted 2 frames on 21 bones" in capsys.readouterr().out
    bpy.ops.wm.open_mainfile(filepath=str(blocked_blend))
    assert hips_keys(bpy, name)[0] == [float(frame) for frame in [*range(1, 102, 10), 106, 111]]
    assert sorted(path.name for path in folder.iterdir()) == ["blocking.blend", "filled.blend"]


def test_batch_reads_the_bone_map_saved_in_the_file_or_interpolates(bpy_module, empty_blend, clip_path, tmp_path):
    """A thigh renamed past recognition maps to the model only through the bone map saved with the
    armature: the command (which registers the add-on's properties itself) reads it; without it the model
    refuses and says so, and --interpolation needs no map."""
    import addon_utils

    import blender_addon
    from blender_addon import bone_map, fill, keys

    bpy = empty_blend
    addon_utils.enable("io_anim_bvh")
    bpy.ops.import_anim.bvh(filepath=str(clip_path), update_scene_fps=True)
    armature = bpy.context.object
    armature.data.bones["UpperLeg_L"].name = "Bein_oben.links"  # Blender renames the F-curves' paths too
    keys.keep_keys(keys.action_fcurves(armature), np.arange(1, 102, 10), keys.KeyStyle())
    unmapped = tmp_path / "unmapped.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(unmapped), copy=True)
    blender_addon.register()
    try:
        bone_map.detect_bone_map(armature, *fill.model_joints(fill.resolve_method("")))
        entries = {entry.joint: entry for entry in armature.data.motionmae_bone_map}
        assert entries["UpperLeg_L"].bone == ""
        entries["UpperLeg_L"].bone = "Bein_oben.links"
        mapped = tmp_path / "mapped.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(mapped), copy=True)
    finally:
        blender_addon.unregister()

    result = run_batch(tmp_path, "fill", mapped, "-o", tmp_path / "filled.blend")
    assert result.returncode == 0, result.stderr
    assert "Filled 10 gaps, 90 frames on 21 bones" in result.stdout
    result = run_batch(tmp_path, "fill", unmapped, "-o", tmp_path / "refused.blend")
    assert result.returncode == 1 and not (tmp_path / "refused.blend").exists()
    assert "core joints UpperLeg_L" in result.stderr
    assert result.stderr.strip().endswith("or choose Spline Interpolation")
    result = run_batch(tmp_path, "fill", unmapped, "-o", tmp_path / "interpolated.blend", "--interpolation")
    assert result.returncode == 0, result.stderr
    assert "Filled 10 gaps, 90 frames on 21 bones" in result.stdout

    thigh = {}
    for method in ("filled", "interpolated"):  # the model's thigh, not interpolation's
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / f"{method}.blend"))
        armature = bpy.data.objects[clip_path.stem]
        pose_bone = armature.pose.bones["Bein_oben.links"]
        rotation = keys.bone_channels(keys.action_fcurves(armature), pose_bone, keys.rotation_property(pose_bone))
        assert list(rotation.keyed_frames()) == list(range(1, 102))
        thigh[method] = rotation.values(np.arange(1, 102))
    assert np.abs(thigh["filled"] - thigh["interpolated"]).max() > 1e-3
