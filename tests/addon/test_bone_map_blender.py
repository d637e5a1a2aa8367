"""Detect Bone Map in Blender (issue 21) on real rigs: every rig of rigs-dev (``/tmp/motionmae-data/rigs-dev``,
imported with Blender's own importers; skipped when the data is absent), Rigify's human metarig, the rig
Rigify generates from it and a deform-only copy of that one (its legs in bone trees of their own).

:data:`RIGS_DEV` holds the bone expected for each of the shipped model's 21 joints on each file (``-``:
the rig has no bone that can stand for the joint); ``tests/addon/bone_map_table.py`` prints them as a table.
"""

from __future__ import annotations

import numpy as np
import pytest

from motionmae_core.motion import bone_names
from motionmae_core.motion.skeleton import Skeleton
from tests.motion.test_bone_names import CONVENTIONS, expected

JOINTS = bone_names.BANDAI_NAMCO_2_JOINTS
MIXAMO_LIMBS = (
    "{p}{side}Shoulder {p}{side}Arm {p}{side}ForeArm {p}{side}Hand",
    "{p}{side}UpLeg {p}{side}Leg {p}{side}Foot {p}{side}ToeBase",
)


def _mixamo(prefix: str) -> dict[str, str | None]:
    centre = " ".join(prefix + name for name in ("Hips", "Spine", "Spine2", "Neck", "Head"))
    return expected(centre, *(limb.replace("{p}", prefix) for limb in MIXAMO_LIMBS))


CMU_MAX = expected(
    "Hips lowerback Chest2 lowerneck Head",
    "{side}Collar {side}Shoulder {side}Elbow {side}Wrist",
    "{side}Hip {side}Knee {side}Ankle {side}Toe",
)
CMU_MOTIONBUILDER = expected(
    "Hips LowerBack Spine1 Neck Head",
    "{side}Shoulder {side}Arm {side}ForeArm {side}Hand",
    "{side}UpLeg {side}Leg {side}Foot {side}ToeBase",
)
CC3 = expected(
    "CC_Base_Hip CC_Base_Waist CC_Base_Spine02 CC_Base_NeckTwist01 CC_Base_Head",
    "CC_Base_{s}_Clavicle CC_Base_{s}_Upperarm CC_Base_{s}_Forearm CC_Base_{s}_Hand",
    "CC_Base_{s}_Thigh CC_Base_{s}_Calf CC_Base_{s}_Foot CC_Base_{s}_ToeBase",
)
HUMANIK = expected(
    "Character1_Hips Character1_Spine Character1_Spine1 Character1_Neck Character1_Head",
    "Character1_{side}Shoulder Character1_{side}Arm Character1_{side}ForeArm Character1_{side}Hand",
    "Character1_{side}UpLeg Character1_{side}Leg Character1_{side}Foot Character1_{side}ToeBase",
)
# IK-style feet hang from the root bone, not the shins: no bone can follow the model's feet
QUATERNIUS_LIMBS = ("Shoulder.{s} UpperArm.{s} LowerArm.{s} {hand}.{s}", "UpperLeg.{s} LowerLeg.{s} - -")

RIGS_DEV = {
    "cmu/cmu_max_bvh11_131_01_startwalkstop.bvh": CMU_MAX,
    "cmu/cmu_max_bvh11_131_03_starthopstop.bvh": CMU_MAX,
    "cmu/cmu_mb_tmoco_02_01_walk.bvh": CMU_MOTIONBUILDER,
    "cmu/cmu_mb_tmoco_05_06_dance.bvh": CMU_MOTIONBUILDER,
    "mixamo/mixamo_alexdg_girl_dance.fbx": _mixamo(""),
    "mixamo/mixamo_alexdg_girl_idle.fbx": _mixamo(""),
    "mixamo/mixamo_bvhpython_test_freebvh.bvh": _mixamo("mixamorig:"),
    "mixamo/mixamo_sbcode_vanguard_bellydance.fbx": _mixamo("mixamorig:"),
    "mixamo/mixamo_sbcode_vanguard_goofyrunning.fbx": _mixamo("mixamorig:"),
    "mixamo/mixamo_sbcode_vanguard_rig_tpose.glb": _mixamo("mixamorig:"),
    "mixamo/mixamo_simondev_dancer_SillyDancing.fbx": _mixamo(""),
    "mixamo/mixamo_simondev_dancer_dance.fbx": _mixamo(""),
    "mixamo/mixamo_simondev_zombie_hiphop.fbx": _mixamo(""),
    "mixamo/mixamo_simondev_zombie_run.fbx": _mixamo(""),
    "mixamo/mixamo_simondev_zombie_walk.fbx": _mixamo(""),
    "other/cc3_iclone_cmu002_03_runjog.bvh": CC3,
    "other/cc3_iclone_cmu002_04_jump_balance.bvh": CC3,
    "other/cc3_iclone_cmu002_05_punch_strike.bvh": CC3,
    "other/cc3_iclone_cmu005_13_dance.bvh": CC3,
    "other/cc3_iclone_cmu006_14_basketball.bvh": CC3,
    "other/hik_mass_backflip.bvh": HUMANIK,
    "other/hik_mass_cart.bvh": HUMANIK,
    "other/hik_mass_kick.bvh": HUMANIK,  # its mesh helpers are named L_Shoulder, L_Foot ... without _RIGMESH
    "other/hik_mass_run.bvh": HUMANIK,
    "other/hik_mass_walk.bvh": HUMANIK,
    "other/lafanlike_delta_Biped_Puppet_LaFan2_Tweaks.fbx": expected(
        "Hips Spine Spine2 Neck Head", *(limb.replace("ToeBase", "Toe").replace("{p}", "") for limb in MIXAMO_LIMBS)
    ),
    "other/mocapbank_bvhpython_test_mocapbank.bvh": expected(
        "Hips Chest Chest2 Neck Head",
        "{side}Collar {side}Shoulder {side}Elbow {side}Wrist",
        "{side}Hip {side}Knee {side}Ankle -",
    ),
    "other/quaternius_KnightCharacter.glb": expected(
        "Body Abdomen Torso Neck Head", *(limb.replace("{hand}", "Palm") for limb in QUATERNIUS_LIMBS)
    ),
    "other/quaternius_cyberpunk_Character.glb": expected(
        "Body Abdomen Chest Neck Head", *(limb.replace("{hand}", "Hand") for limb in QUATERNIUS_LIMBS)
    ),
    "other/zeggs_LaForgeMale_rig.fbx": expected(
        "Hips Spine Spine3 Neck Head", *(limb.replace("{p}", "") for limb in MIXAMO_LIMBS)
    ),
}
RIGIFY_METARIG = expected(
    "spine spine.001 spine.003 spine.004 spine.006",
    "shoulder.{s} upper_arm.{s} forearm.{s} hand.{s}",
    "thigh.{s} shin.{s} foot.{s} toe.{s}",
)
RIGIFY_GENERATED = expected(
    "DEF-spine DEF-spine.001 DEF-spine.003 DEF-spine.004 DEF-spine.006",
    "DEF-shoulder.{s} DEF-upper_arm.{s} DEF-forearm.{s} DEF-hand.{s}",
    "DEF-thigh.{s} DEF-shin.{s} DEF-foot.{s} DEF-toe.{s}",
)

# each limb's deform bones are a bone tree of their own: only the hips can follow the model
RIGIFY_DEFORM_ONLY = {joint: ("DEF-spine" if joint == "Hips" else None) for joint in JOINTS}


def import_rig(bpy, path):
    """The armature Blender's own importer makes of a BVH, FBX or glTF file."""
    import addon_utils

    if path.suffix == ".bvh":
        addon_utils.enable("io_anim_bvh")
        bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode="QUATERNION")
    elif path.suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    else:
        bpy.ops.import_scene.gltf(filepath=str(path))
    return next(obj for obj in bpy.context.scene.objects if obj.type == "ARMATURE")


def rigify_rigs(bpy):
    """(Rigify's human metarig, the rig Rigify generates from it)."""
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.pose.rigify_generate()
    rig = next(obj for obj in bpy.context.scene.objects if obj.type == "ARMATURE" and obj is not metarig)
    return metarig, rig


def deform_only_copy(bpy, rig):
    """``rig`` with its non-deform bones deleted, as for a game engine: each limb's deform bones, which hang
    from ORG- bones, become a bone tree of their own."""
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for bone in [bone for bone in rig.data.edit_bones if not bone.name.startswith("DEF-")]:
        rig.data.edit_bones.remove(bone)
    bpy.ops.object.mode_set(mode="OBJECT")
    return rig


def detected_map(bpy, armature) -> tuple[dict[str, str | None], list[str]]:
    """Detect Bone Map's result on ``armature`` (through the operator) and its notes on bones left out."""
    from blender_addon import bone_map, fill

    bpy.context.view_layer.objects.active = armature
    assert bpy.ops.motionmae.detect_bone_map() == {"FINISHED"}
    found = {entry.joint: entry.bone or None for entry in armature.data.motionmae_bone_map}
    _, notes = bone_map.detect_bone_map(armature, *fill.model_joints(fill.resolve_method("")))
    return found, notes


@pytest.fixture(scope="module")
def addon(bpy_module):
    import blender_addon

    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


@pytest.fixture(scope="session")
def rigs_dev_dir(data_cache):
    path = data_cache / "rigs-dev"
    if not path.is_dir():
        pytest.skip(f"rigs-dev data absent at {path}")
    return path


def skip_where_blender_crashes_at_exit(bpy, what: str) -> None:
    """bpy 4.2 as a Python module dies with a segmentation fault when the interpreter exits after its glTF
    importer or Rigify has run (every test passes, the process then exits with 139): these run on 5.0."""
    if bpy.app.version < (4, 4, 0):
        pytest.skip(f"{what} crashes bpy {bpy.app.version_string} at interpreter exit; tested on bpy 5.0")


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.parametrize("filename", RIGS_DEV)
def test_detect_bone_map_on_the_rigs_of_rigs_dev(addon, empty_blend, rigs_dev_dir, filename):
    path = rigs_dev_dir / filename
    if not path.exists():
        pytest.skip(f"{path} absent")
    if path.suffix == ".glb":
        skip_where_blender_crashes_at_exit(empty_blend, "the glTF importer")
    found, _ = detected_map(empty_blend, import_rig(empty_blend, path))
    assert found == RIGS_DEV[filename]


@pytest.mark.blender
def test_detect_bone_map_on_rigifys_metarig_and_generated_rig(addon, empty_blend):
    skip_where_blender_crashes_at_exit(empty_blend, "Rigify")
    metarig, rig = rigify_rigs(empty_blend)
    assert detected_map(empty_blend, metarig) == (RIGIFY_METARIG, [])
    assert detected_map(empty_blend, rig) == (RIGIFY_GENERATED, [])


@pytest.mark.blender
def test_a_deform_only_rigify_copy_gives_a_map_and_a_clear_message(addon, empty_blend):
    """The trial's traceback (StopIteration in common_ancestor) in Detect Bone Map and Fill Gaps."""
    from blender_addon import fill

    bpy = empty_blend
    skip_where_blender_crashes_at_exit(bpy, "Rigify")
    _, rig = rigify_rigs(bpy)
    copy = deform_only_copy(bpy, rig)
    assert len([bone for bone in copy.data.bones if bone.parent is None]) > 1
    found, notes = detected_map(bpy, copy)
    assert found == RIGIFY_DEFORM_ONLY
    assert "bone 'DEF-thigh.L' (UpperLeg_L) is in a bone tree apart from 'DEF-spine' (Hips)" in notes
    assert "bone 'DEF-upper_arm.L' is in a bone tree apart from 'DEF-shoulder.L'" in notes

    copy.data.motionmae_bone_map.clear()  # Fill Gaps matches the bones by name itself
    copy.keyframe_insert('pose.bones["DEF-spine"].location', frame=1)
    skeleton = Skeleton(JOINTS, np.array(bone_names.BANDAI_NAMCO_2_PARENTS), np.ones((len(JOINTS), 3)))
    method = type("Method", (), {"skeleton": skeleton, "window_length": 64})()
    message = r"^Only 1 of the model's 21 joints .* not the core joints Spine, UpperArm_L, "
    with pytest.raises(fill.MotionMAEError, match=message):
        fill.fill_gaps(copy, bpy.context.scene, method=method)


# the naming conventions of tests/motion/test_bone_names.py with a bone for every joint, whose names a
# Bandai-Namco take can be given (Rigify's are tested on the rigs Rigify makes, tests/addon/test_rigify.py;
# a convention without a toe or a foot bone hangs its other bones differently, tested on its own hierarchy)
RENAMED_CONVENTIONS = [
    name for name, (_, bones) in CONVENTIONS.items() if not name.startswith("Rigify") and None not in bones.values()
]


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
@pytest.mark.parametrize("convention", RENAMED_CONVENTIONS)
def test_fill_gaps_and_predict_continuation_run_with_each_conventions_names(addon, empty_blend, bandai_dir, convention):
    """A Bandai-Namco-2 walk, its bones renamed as the convention names them, keyed every 10th frame: the bone
    map finds all 21 joints, and both operations run: Predict Continuation keys all 21 bones, Fill Gaps
    too unless it keeps the take's curves."""
    import addon_utils

    from blender_addon import fill, keys

    addon_utils.enable("io_anim_bvh")
    path = bandai_dir / "dataset-2_walk_normal_005.bvh"
    empty_blend.ops.import_anim.bvh(filepath=str(path), rotate_mode="QUATERNION", update_scene_fps=True)
    armature = empty_blend.context.object
    bones = CONVENTIONS[convention][1]
    for joint, bone in bones.items():
        armature.data.bones[joint].name = bone
    keys.keep_keys(keys.action_fcurves(armature), np.arange(1, 62, 10), keys.KeyStyle())
    model = fill.resolve_method("")
    if isinstance(model, str):
        pytest.skip("this checkout ships no weights (motionmae_core/weights/*.npz)")
    assert fill.read_armature_motion(armature, empty_blend.context.scene, model).bones == list(bones.values())
    scene = empty_blend.context.scene
    filled = fill.fill_gaps(armature, scene, method=model)
    assert filled.gaps == 6 and filled.bones == (0 if filled.kept_curves else 21)  # kept curves: nothing keyed
    assert fill.predict_continuation(armature, scene, num_frames=10, method=model).bones == 21


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
@pytest.mark.parametrize("filename", RIGS_DEV)
def test_fill_gaps_and_predict_continuation_run_on_the_rigs_of_rigs_dev(addon, empty_blend, rigs_dev_dir, filename):
    """Each third-party rig with motion, as its importer brings it in, keyed every 10th of its first 61 frames:
    both operations run: Predict Continuation keys every bone of the bone map that the take animates, Fill
    Gaps too unless it keeps the take's curves."""
    from blender_addon import fill, keys, rig_benchmark

    path = rigs_dev_dir / filename
    if not path.exists():
        pytest.skip(f"{path} absent")
    if path.suffix == ".glb":
        skip_where_blender_crashes_at_exit(empty_blend, "the glTF importer")
    armature = import_rig(empty_blend, path)
    fcurves = keys.action_fcurves(armature)
    span = rig_benchmark.key_span(fcurves, 61) if fcurves is not None else None
    if span is None:
        pytest.skip(f"{filename} has no motion")
    keys.keep_keys(fcurves, rig_benchmark.animator_key_frames(*span, 10), keys.KeyStyle())
    model = fill.resolve_method("")
    if isinstance(model, str):
        pytest.skip("this checkout ships no weights (motionmae_core/weights/*.npz)")
    scene = empty_blend.context.scene
    take = fill.read_armature_motion(armature, scene, model)
    assert take.bones == list(RIGS_DEV[filename].values())
    animated = int(take.animated.sum())  # a glTF clip may leave some bones without keys
    assert animated >= 12
    filled = fill.fill_gaps(armature, scene, method=model)
    assert filled.gaps > 0 and filled.bones == (0 if filled.kept_curves else animated)  # kept curves: nothing keyed
    assert fill.predict_continuation(armature, scene, num_frames=10, method=model).bones == animated
