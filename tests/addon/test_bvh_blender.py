"""A BVH file written by write_bvh, imported by Blender's own importer, puts every joint where our FK does."""

import numpy as np
import pytest

from motionmae_core.motion.bvh import read_bvh, write_bvh

pytestmark = [pytest.mark.real_data, pytest.mark.blender]

# the importer's defaults, spelled out: BVH -Z forward / Y up becomes Blender's Y forward / Z up
AXIS_FORWARD, AXIS_UP = "-Z", "Y"


@pytest.mark.parametrize("euler_order", ["ZXY", "XYZ"])
def test_blender_import_of_written_bvh_matches_forward_kinematics(empty_blend, bandai_dir, tmp_path, euler_order):
    bpy = empty_blend
    import addon_utils
    from bpy_extras.io_utils import axis_conversion

    motion = read_bvh(sorted(bandai_dir.glob("*.bvh"))[0])
    path = tmp_path / "written.bvh"
    write_bvh(path, motion, euler_order=euler_order)

    addon_utils.enable("io_anim_bvh")
    bpy.ops.import_anim.bvh(
        filepath=str(path), rotate_mode="QUATERNION", axis_forward=AXIS_FORWARD, axis_up=AXIS_UP, global_scale=1.0
    )
    armature = bpy.context.view_layer.objects.active
    assert armature.type == "ARMATURE"
    assert [bone.name for bone in armature.pose.bones] == list(motion.skeleton.names)

    to_blender = np.array(axis_conversion(from_forward=AXIS_FORWARD, from_up=AXIS_UP))
    expected = motion.global_positions() @ to_blender.T
    scene = bpy.context.scene
    frames = np.linspace(0, motion.num_frames - 1, 4).astype(int)
    for frame in frames:
        # the importer keys BVH frame i at scene frame frame_start + i, frame_start = 1
        scene.frame_set(int(frame) + 1)
        evaluated = armature.evaluated_get(bpy.context.evaluated_depsgraph_get())
        heads = np.array([evaluated.matrix_world @ bone.head for bone in evaluated.pose.bones])
        np.testing.assert_allclose(heads, expected[frame], atol=1e-3, err_msg=f"frame {frame}")
