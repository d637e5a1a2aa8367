"""Fill Gaps on the rigs animators use (issue 7): bones found by name, rest poses aligned, and a fill on
the rig that equals the fill on the model's own skeleton.

The Blender tests build a Mixamo-named armature (A-pose, Y-up armature
space scaled by 0.01 as Mixamo's FBX files come in, other proportions,
random bone rolls, extra spine, finger and end bones) and a Rigify-style
deform chain (T-pose, twist segments, other rotation modes), drive each with
a Bandai-Namco-2 test clip through this file's own retarget (each bone's
global rotation follows its joint's, relative to the rest alignment), keep
keys on some frames, fill, and read the result back through Blender's own
pose evaluation onto the model's skeleton. Each rig's rest pose is the
model's natural pose (:func:`motionmae_core.motion.retarget.natural_pose`, the
dataset's twist conventions) with the legs straightened and the arms turned
out, scaled per body part; the add-on must find it again from the bones'
heads and tails alone.

The fill goes through the model's code path (bone map, rest alignment,
windows) with each of :data:`METHODS`: :class:`SkeletonInterpolation`, which
interpolates on the model's skeleton and so checks the conversion to and from
the rig exactly, and the shipped weights (``motionmae_core/weights/*.npz``),
the model the add-on runs by default.
"""

from pathlib import Path

import numpy as np
import pytest

from motionmae_core.motion import baselines, bone_names, bvh, engine, framing, retarget
from motionmae_core.motion import rotations as R
from motionmae_core.motion.skeleton import Motion, Skeleton, forward_kinematics

WEIGHTS_DIR = Path(__file__).resolve().parents[2] / "motionmae_core" / "weights"
METHODS = ["interpolation", *sorted(path.name for path in WEIGHTS_DIR.glob("*.npz"))]
NUM_FRAMES = 121  # clip frames 0..120 on Blender frames 1..121
C = retarget.ARMATURE_FROM_MODEL
DOWN = np.array([0.0, -1.0, 0.0])


class SkeletonInterpolation:
    """Interpolation between keys, shaped like a model (:class:`motionmae_core.motion.engine.MotionModel`):
    the fill takes the model's path (bone map, rest alignment, windows) and works on its skeleton."""

    window_length = 64

    def __init__(self, skeleton: Skeleton):
        self.skeleton = skeleton

    def complete(self, root_positions, local_quaternions, known):
        return baselines.interpolate_between_keys(root_positions, local_quaternions, known)


def load_method(name: str, skeleton: Skeleton):
    if name == "interpolation":
        return SkeletonInterpolation(skeleton)
    runtime = pytest.importorskip("motionmae_core.runtime", reason="the torch-free runtime has not landed")
    return runtime.load_model(WEIGHTS_DIR / name)


def angles_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between quaternions (..., 4)."""
    dots = np.abs((R.normalize_quaternion(a) * R.normalize_quaternion(b)).sum(-1))
    return np.degrees(2.0 * np.arccos(np.clip(dots, 0.0, 1.0)))


# ---------------------------------------------------------------- names


def _hierarchy(spec):
    names = [name for name, _ in spec]
    return names, [names.index(parent) if parent else -1 for _, parent in spec]


def _model_names():
    return list(bone_names.BANDAI_NAMCO_2_JOINTS)


def _mixamo_names(prefix="mixamorig:"):
    spec = [("Hips", None), ("Spine", "Hips"), ("Spine1", "Spine"), ("Spine2", "Spine1"), ("Neck", "Spine2")]
    spec += [("Head", "Neck"), ("HeadTop_End", "Head")]
    for side in ("Left", "Right"):
        spec += [(f"{side}Shoulder", "Spine2"), (f"{side}Arm", f"{side}Shoulder"), (f"{side}ForeArm", f"{side}Arm")]
        spec += [(f"{side}Hand", f"{side}ForeArm"), (f"{side}HandIndex1", f"{side}Hand")]
        spec += [(f"{side}HandThumb1", f"{side}Hand"), (f"{side}UpLeg", "Hips"), (f"{side}Leg", f"{side}UpLeg")]
        spec += [(f"{side}Foot", f"{side}Leg"), (f"{side}ToeBase", f"{side}Foot"), (f"{side}Toe_End", f"{side}ToeBase")]
    spec = [(prefix + name, prefix + parent if parent else None) for name, parent in spec]
    joints = ["Hips", "Spine", "Spine2", "Neck", "Head"]
    for side in ("Left", "Right"):
        joints += [f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand"]
    for side in ("Left", "Right"):
        joints += [f"{side}UpLeg", f"{side}Leg", f"{side}Foot", f"{side}ToeBase"]
    return spec, [prefix + name for name in joints]


def _rigify_names():
    spec = [("DEF-spine", None)] + [
        (f"DEF-spine.{i:03d}", f"DEF-spine.{i - 1:03d}" if i > 1 else "DEF-spine") for i in range(1, 7)
    ]
    for s in "LR":
        spec += [
            (f"DEF-pelvis.{s}", "DEF-spine"),
            (f"DEF-thigh.{s}", "DEF-spine"),
            (f"DEF-thigh.{s}.001", f"DEF-thigh.{s}"),
        ]
        spec += [(f"DEF-shin.{s}", f"DEF-thigh.{s}.001"), (f"DEF-shin.{s}.001", f"DEF-shin.{s}")]
        spec += [(f"DEF-foot.{s}", f"DEF-shin.{s}.001"), (f"DEF-toe.{s}", f"DEF-foot.{s}")]
        spec += [(f"DEF-shoulder.{s}", "DEF-spine.003"), (f"DEF-breast.{s}", "DEF-spine.003")]
        spec += [(f"DEF-upper_arm.{s}", f"DEF-shoulder.{s}"), (f"DEF-upper_arm.{s}.001", f"DEF-upper_arm.{s}")]
        spec += [(f"DEF-forearm.{s}", f"DEF-upper_arm.{s}.001"), (f"DEF-forearm.{s}.001", f"DEF-forearm.{s}")]
        spec += [(f"DEF-hand.{s}", f"DEF-forearm.{s}.001")]
    joints = ["DEF-spine", "DEF-spine.001", "DEF-spine.003", "DEF-spine.004", "DEF-spine.006"]
    for s in "LR":
        joints += [f"DEF-shoulder.{s}", f"DEF-upper_arm.{s}", f"DEF-forearm.{s}", f"DEF-hand.{s}"]
    for s in "LR":
        joints += [f"DEF-thigh.{s}", f"DEF-shin.{s}", f"DEF-foot.{s}", f"DEF-toe.{s}"]
    return spec, joints


def _cmu_names():
    spec = [("Hips", None), ("LowerBack", "Hips"), ("Spine", "LowerBack"), ("Spine1", "Spine"), ("Neck", "Spine1")]
    spec += [("Neck1", "Neck"), ("Head", "Neck1")]
    for side, s in (("Left", "L"), ("Right", "R")):
        spec += [(f"{s}HipJoint", "Hips"), (f"{side}UpLeg", f"{s}HipJoint"), (f"{side}Leg", f"{side}UpLeg")]
        spec += [(f"{side}Foot", f"{side}Leg"), (f"{side}ToeBase", f"{side}Foot"), (f"{side}Shoulder", "Spine1")]
        spec += [(f"{side}Arm", f"{side}Shoulder"), (f"{side}ForeArm", f"{side}Arm"), (f"{side}Hand", f"{side}ForeArm")]
        spec += [(f"{side}FingerBase", f"{side}Hand"), (f"{s}Thumb", f"{side}Hand")]
    # the model's spine is the first bone above the hips (LowerBack, not CMU's middle bone "Spine"),
    # its chest the bone both arms hang from
    joints = ["Hips", "LowerBack", "Spine1", "Neck", "Head"]
    for side in ("Left", "Right"):
        joints += [f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand"]
    for side in ("Left", "Right"):
        joints += [f"{side}UpLeg", f"{side}Leg", f"{side}Foot", f"{side}ToeBase"]
    return spec, joints


def _generic_names(name_of):
    """A plain rig (game-engine style centre bones) whose limb bones are named ``name_of(words, side)``."""
    arm = (("shoulder",), ("upper", "arm"), ("lower", "arm"), ("hand",))
    leg = (("thigh",), ("calf",), ("foot",), ("toe",))
    spec = [("pelvis", None), ("spine_01", "pelvis"), ("spine_02", "spine_01"), ("neck_01", "spine_02")]
    spec += [("head", "neck_01")]
    joints = ["pelvis", "spine_01", "spine_02", "neck_01", "head"]
    for chain, top in ((arm, "spine_02"), (leg, "pelvis")):
        for side in "LR":
            names = [name_of(words, side) for words in chain]
            spec += list(zip(names, [top, *names[:-1]], strict=True))
            joints += names
    return spec, joints


def _own_names():
    joints, parents = bone_names.BANDAI_NAMCO_2_JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS
    spec = [(joint, joints[parent] if parent >= 0 else None) for joint, parent in zip(joints, parents, strict=True)]
    return spec, list(joints)


def _title(words):
    return "".join(word.title() for word in words)


NAMING_CONVENTIONS = {
    "the model's own (BVH import)": _own_names(),
    "Mixamo": _mixamo_names(),
    "Mixamo without namespace": _mixamo_names(prefix=""),
    "Rigify deform": _rigify_names(),
    "CMU BVH": _cmu_names(),
    "upperarm.L": _generic_names(lambda words, side: "".join(words) + f".{side}"),
    "upper_arm_l": _generic_names(lambda words, side: "_".join(words) + f"_{side.lower()}"),
    "UpperArm_L": _generic_names(lambda words, side: _title(words) + f"_{side}"),
    "LeftUpperArm": _generic_names(lambda words, side: ("Left" if side == "L" else "Right") + _title(words)),
}


@pytest.mark.parametrize("convention", NAMING_CONVENTIONS)
def test_common_naming_conventions_map_onto_the_model_joints(convention):
    spec, expected = NAMING_CONVENTIONS[convention]
    names, parents = _hierarchy(spec)
    matched = bone_names.match_bones(
        bone_names.BANDAI_NAMCO_2_JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS, names, parents
    )
    assert [names[bone] if bone is not None else None for bone in matched] == expected


def test_limb_names_and_bones_that_are_no_body_part():
    assert bone_names.limb_part("mixamorig:LeftUpLeg") == ("thigh", "L", 0)
    assert bone_names.limb_part("DEF-upper_arm.R.001") == ("upper_arm", "R", 1)
    assert bone_names.limb_part("Bip01 R Calf") == ("shin", "R", 1)
    assert bone_names.limb_part("upper_arm_l") == ("upper_arm", "L", 0)
    for helper in ("LHipJoint", "upperarm_twist_01_l", "LeftToe_End", "mixamorig:LeftHandIndex1", "thigh_ik.L",
                   "DEF-pelvis.L", "Hips", "LeftFingerBase", "MCH-forearm.L"):  # fmt: skip
        assert bone_names.limb_part(helper) is None, helper


def test_missing_core_joints_are_named():
    spec, _ = _mixamo_names()
    names, parents = _hierarchy(
        [(name, parent) for name, parent in spec if "Leg" not in name and "Foot" not in name and "Toe" not in name]
    )
    joints, joint_parents = bone_names.BANDAI_NAMCO_2_JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS
    matched = bone_names.match_bones(joints, joint_parents, names, parents)
    # without legs the hips are the bone named so below the chest
    assert matched[0] == names.index("mixamorig:Hips")
    missing = bone_names.missing_core_joints(joints, joint_parents, matched)
    assert missing == ["UpperLeg_L", "LowerLeg_L", "UpperLeg_R", "LowerLeg_R"]
    without_hips = [None if joint == 0 else bone for joint, bone in enumerate(matched)]
    assert bone_names.missing_core_joints(joints, joint_parents, without_hips)[0] == "Hips"
    assert bone_names.missing_core_joints(joints, joint_parents, joints) == []


# ---------------------------------------------------------------- rest alignment and conversion (numpy)


@pytest.fixture(scope="module")
def model_skeleton(bandai_dir) -> Skeleton:
    return bvh.read_bvh(bandai_dir / "dataset-2_walk_normal_005.bvh").skeleton


def _random_rotations(rng, count):
    return R.quaternion_to_matrix(R.normalize_quaternion(rng.normal(size=(count, 4))))


@pytest.mark.real_data
def test_armature_of_the_models_own_layout_aligns_with_the_identity(model_skeleton):
    """Blender's BVH import: rest heads at the offsets, any bone axes; its rest pose is the zero pose."""
    rng = np.random.default_rng(5)
    positions = forward_kinematics(np.tile(np.eye(3), (21, 1, 1)), np.array([0.0, 90.0, 0.0]), model_skeleton)[1]
    rest = np.tile(np.eye(4), (21, 1, 1))
    rest[:, :3, :3] = _random_rotations(rng, 21)
    rest[:, :3, 3] = positions @ C.T
    rig = retarget.Rig(model_skeleton.names, model_skeleton.parents, rest, rest[:, :3, 3] + rng.normal(size=(21, 3)))
    aligned = retarget.align_rest_poses(rig, model_skeleton, np.arange(21))
    np.testing.assert_allclose(np.abs(aligned.reference_pose[:, 0]), 1.0, atol=1e-9)
    assert aligned.scale == pytest.approx(1.0)


def _chain_rig(rng):
    """Five bones: an unmapped top bone, the root's bone, an unmapped twist bone, two more mapped."""
    world = np.eye(4)
    world[:3, :3] = 0.01 * _random_rotations(rng, 1)[0]
    world[:3, 3] = [1.0, 2.0, 3.0]
    rest = np.tile(np.eye(4), (5, 1, 1))
    rest[:, :3, :3] = _random_rotations(rng, 5)
    rest[:, :3, 3] = rng.normal(size=(5, 3)) * 20.0
    rig = retarget.Rig(("top", "hips", "twist", "spine", "head"), [-1, 0, 1, 2, 3], rest, rest[:, :3, 3] + 1.0, world)
    skeleton = Skeleton(("Hips", "Spine", "Head"), [-1, 0, 1], rng.normal(size=(3, 3)))
    return rig, skeleton


def _posed_world_matrices(rig, quaternions, locations):
    """The test's own Blender pose: M_b = M_parent B_parent^-1 B_b basis_b, in world space."""
    basis = np.tile(np.eye(4), quaternions.shape[:2] + (1, 1))
    basis[..., :3, :3] = R.quaternion_to_matrix(quaternions)
    basis[..., :3, 3] = locations
    posed = []
    for bone, parent in enumerate(rig.parents):
        frame = rig.rest_matrices[bone]
        if parent >= 0:
            frame = posed[parent] @ np.linalg.inv(rig.rest_matrices[parent]) @ frame
        posed.append(frame @ basis[:, bone])
    return rig.world_matrix @ np.stack(posed, axis=1)


def test_rig_to_model_follows_the_bones_global_rotations_and_inverts():
    rng = np.random.default_rng(6)
    rig, skeleton = _chain_rig(rng)
    reference = R.normalize_quaternion(rng.normal(size=(3, 4)))
    mapping = retarget.Retarget(rig, skeleton, [1, 3, 4], reference, scale=80.0)
    assert mapping.chains == ((0,), (2,), ())
    quaternions = R.normalize_quaternion(rng.normal(size=(7, 5, 4)))
    locations = rng.normal(size=(7, 5, 3))
    root_positions, local = retarget.rig_to_model(mapping, quaternions, locations)

    # G_j = C^-1 (W M_b) (W B_b)^-1 C R_j without the object's scale; the root at its posed head, scaled
    posed = _posed_world_matrices(rig, quaternions, locations)
    object_scale = np.cbrt(np.linalg.det(rig.world_matrix[:3, :3]))
    posed_rotations = posed[:, [1, 3, 4], :3, :3] / object_scale
    world_rest = np.swapaxes(rig.world_rest_rotations[[1, 3, 4]], -1, -2)
    global_rotations = C.T @ posed_rotations @ world_rest @ C @ R.quaternion_to_matrix(reference)
    expected = R.quaternion_to_matrix(local)
    expected[:, 1:] = global_rotations[:, [0, 1]] @ expected[:, 1:]
    np.testing.assert_allclose(expected, global_rotations, atol=1e-6)
    np.testing.assert_allclose(root_positions, 80.0 * posed[:, 1, :3, 3] @ C, atol=1e-9)

    pose, root_locations = retarget.model_to_rig(mapping, root_positions, local, quaternions, locations)
    np.testing.assert_allclose(pose, quaternions[:, [1, 3, 4]], atol=1e-9)  # the same sign, too
    np.testing.assert_allclose(root_locations, locations[:, 1], atol=1e-9)


def test_pose_matrices_and_basis_values_convert_both_ways_and_a_stretch_is_left_out():
    rng = np.random.default_rng(8)
    rig, _ = _chain_rig(rng)
    quaternions = R.standardize_quaternion(R.normalize_quaternion(rng.normal(size=(7, 5, 4))))
    locations = rng.normal(size=(7, 5, 3))
    poses = retarget.basis_to_pose(rig, quaternions, locations)
    np.testing.assert_allclose(rig.world_matrix @ poses, _posed_world_matrices(rig, quaternions, locations))

    stretched = poses.copy()
    stretched[..., :3, 1] *= 1.7  # Blender's Stretch To scales a bone along its Y axis
    back_quaternions, back_locations = retarget.pose_to_basis(rig, stretched)
    np.testing.assert_allclose(R.standardize_quaternion(back_quaternions), quaternions, atol=1e-9)
    np.testing.assert_allclose(back_locations, locations, atol=1e-9)


def test_a_deform_rig_hangs_each_deform_bone_from_the_one_it_follows():
    # as Rigify generates them: DEF-thigh.L hangs from the mechanism bone ORG-spine, whose deform bone is DEF-spine
    names = ["root", "DEF-spine", "DEF-spine.001", "torso", "ORG-spine", "DEF-thigh.L", "DEF-shin.L", "DEF-face"]
    parents = [-1, 0, 1, 0, 3, 4, 5, 2]
    rest = np.tile(np.eye(4), (len(names), 1, 1))
    rest[:, :3, 3] = np.arange(len(names))[:, None]
    rig = retarget.Rig(names, parents, rest, rest[:, :3, 3] + 1.0)
    deform = retarget.deform_rig(rig, ["DEF-shin.L", "DEF-spine.001"])
    assert deform.names == ("DEF-spine", "DEF-spine.001", "DEF-thigh.L", "DEF-shin.L")
    assert deform.parents.tolist() == [-1, 0, 0, 2]
    np.testing.assert_array_equal(deform.rest_matrices, rest[[1, 2, 5, 6]])
    with pytest.raises(ValueError, match="'torso' is not a deform bone"):
        retarget.deform_rig(rig, ["torso"])


def _rig_without_shoulder_and_toe_bones(rig_body: Skeleton, reference: np.ndarray):
    """A rig in metres of ``rig_body``'s proportions posed in ``reference`` (global rotations of its joints),
    any bone axes, no shoulder and toe bones: the feet point their tails at the toes; and its bone map."""
    names, parents = rig_body.names, rig_body.parents
    local = reference.copy()
    local[1:] = np.swapaxes(reference[parents[1:]], -1, -2) @ reference[1:]
    heads = forward_kinematics(local, np.zeros(3), rig_body)[1] * 0.01 @ C.T
    kept = [joint for joint, name in enumerate(names) if not name.startswith(("Shoulder", "Toes"))]

    def kept_parent(joint):
        parent = parents[joint]
        while parent >= 0 and parent not in kept:
            parent = parents[parent]
        return kept.index(parent) if parent >= 0 else -1

    rest = np.tile(np.eye(4), (len(kept), 1, 1))
    rest[:, :3, :3] = _random_rotations(np.random.default_rng(8), len(kept))
    rest[:, :3, 3] = heads[kept]
    # tails at the next joint's head: only the feet's matter (at the toes), every other bone has a mapped child
    tails = np.array([heads[joint + 1] if joint + 1 < len(names) else heads[joint] + 0.01 for joint in kept])
    rig = retarget.Rig([names[joint] for joint in kept], [kept_parent(joint) for joint in kept], rest, tails)
    return rig, np.array([kept.index(joint) if joint in kept else -1 for joint in range(len(names))])


@pytest.mark.real_data
def test_rest_alignment_recovers_the_rest_pose_of_a_rig_without_shoulder_and_toe_bones(model_skeleton):
    """The model's body at 0.8 its size in an A-pose (facing elsewhere): the arms hang straight from the chest."""
    reference = rest_pose(model_skeleton, 30.0, 70.0)
    smaller = Skeleton(model_skeleton.names, model_skeleton.parents, 0.8 * model_skeleton.offsets)
    rig, joint_bones = _rig_without_shoulder_and_toe_bones(smaller, reference)
    aligned = retarget.align_rest_poses(rig, model_skeleton, joint_bones)
    assert angles_between(aligned.reference_pose, R.matrix_to_quaternion(reference)).max() < 1e-4
    assert aligned.scale == pytest.approx(100.0 / 0.8)
    # the same proportions: the model's own body, up to the joints below a missing bone (also the model's)
    np.testing.assert_allclose(aligned.body.offsets, model_skeleton.offsets, atol=1e-3)


@pytest.mark.real_data
def test_the_body_has_the_rigs_proportions_in_the_skeletons_units(model_skeleton):
    """Legs a fifth longer and arms shorter than the model's: each joint of the retarget's body lies from
    its parent as the rig's bones do, scaled by the hips' height to the skeleton's units; a joint whose parent
    has no bone (the upper arms, below the shoulders) keeps the skeleton's offset."""
    names = model_skeleton.names
    proportions = np.array(
        [1.2 if "Leg" in name or "Foot" in name else 0.7 if "Arm" in name else 1.0 for name in names]
    )
    rig_body = Skeleton(names, model_skeleton.parents, proportions[:, None] * model_skeleton.offsets)
    rig, joint_bones = _rig_without_shoulder_and_toe_bones(rig_body, rest_pose(model_skeleton, 30.0, 70.0))
    aligned = retarget.align_rest_poses(rig, model_skeleton, joint_bones)
    parent_bones = joint_bones[np.maximum(model_skeleton.parents, 0)]
    from_the_rig = (joint_bones >= 0) & (parent_bones >= 0)
    from_the_rig[0] = False
    expected = np.where(from_the_rig[:, None], 0.01 * aligned.scale * rig_body.offsets, model_skeleton.offsets)
    # to within the rest alignment's best fit of the chest to its several bones (the neck, by 2 %)
    misses = np.linalg.norm(aligned.body.offsets - expected, axis=-1)
    assert np.all(misses <= 0.025 * np.linalg.norm(expected, axis=-1))
    assert {names[joint] for joint in np.flatnonzero(~from_the_rig)} >= {"UpperArm_L", "UpperArm_R"}


def test_a_bone_map_against_the_hierarchy_is_refused():
    rig, skeleton = _chain_rig(np.random.default_rng(7))
    with pytest.raises(ValueError, match="bone 'spine' for joint Head is not below bone 'head' for joint Spine"):
        retarget.Retarget(rig, skeleton, [1, 4, 3], np.tile([1.0, 0, 0, 0], (3, 1)))
    with pytest.raises(ValueError, match="no bone stands for the root joint Hips"):
        retarget.Retarget(rig, skeleton, [-1, 3, 4], np.tile([1.0, 0, 0, 0], (3, 1)))


@pytest.mark.real_data
def test_natural_pose_is_the_mean_walking_pose(bandai_dir, model_skeleton):
    clips = [bvh.read_bvh(path) for path in sorted(bandai_dir.glob("dataset-2_walk_normal_*.bvh"))]
    assert len(clips) == 24
    quaternions = np.concatenate([clip.local_quaternions for clip in clips])
    turn = framing.yaw_quaternion(framing.facing_yaw(quaternions[:, 0]))
    quaternions[:, 0] = R.quaternion_multiply(turn, quaternions[:, 0])
    # the mean rotation: the principal eigenvector of sum q q^T
    means = np.linalg.eigh(np.einsum("tji,tjk->jik", quaternions, quaternions))[1][..., -1]
    stored = retarget.natural_pose(model_skeleton)
    assert angles_between(means, stored).max() < 0.05


# ---------------------------------------------------------------- rigs in Blender


@pytest.fixture(scope="module")
def addon(bpy_module):
    import blender_addon

    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


def load_clip(bandai_dir, name) -> Motion:
    path = bandai_dir / name
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    clip = bvh.read_bvh(path)
    return Motion(clip.skeleton, clip.root_positions[:NUM_FRAMES], clip.local_quaternions[:NUM_FRAMES], clip.frame_time)


def _swing(a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    return R.axis_angle_to_matrix(axis / np.linalg.norm(axis) * np.arctan2(np.linalg.norm(axis), a @ b))


def rest_pose(skeleton: Skeleton, arm_angle: float, facing: float) -> np.ndarray:
    """The skeleton's global rotations (J, 3, 3) in a rig's rest pose: its natural pose with straight legs
    hanging down and the arms turned out sideways, ``arm_angle`` degrees below the horizontal (T-pose: 0),
    all turned by ``facing`` degrees about the vertical."""
    rotations, positions = forward_kinematics(
        R.quaternion_to_matrix(retarget.natural_pose(skeleton)), np.zeros(3), skeleton
    )
    index = skeleton.index

    def below(joint):
        return [joint] + [d for child in skeleton.children(joint) for d in below(child)]

    def turn(joint, rotation):
        for moved in below(joint):
            rotations[moved] = rotation @ rotations[moved]
            positions[moved] = positions[joint] + rotation @ (positions[moved] - positions[joint])

    for side, other in (("L", "R"), ("R", "L")):
        thigh, knee, ankle = index(f"UpperLeg_{side}"), index(f"LowerLeg_{side}"), index(f"Foot_{side}")
        turn(thigh, _swing(positions[knee] - positions[thigh], DOWN))
        turn(knee, _swing(positions[ankle] - positions[knee], positions[knee] - positions[thigh]))
        shoulder, elbow = index(f"UpperArm_{side}"), index(f"LowerArm_{side}")
        sideways = positions[shoulder] - positions[index(f"UpperArm_{other}")]
        sideways[1] = 0.0
        target = (
            np.cos(np.radians(arm_angle)) * sideways / np.linalg.norm(sideways) + np.sin(np.radians(arm_angle)) * DOWN
        )
        turn(shoulder, _swing(positions[elbow] - positions[shoulder], target))
    return R.axis_angle_to_matrix(np.array([0.0, np.radians(facing), 0.0])) @ rotations


class DrivenRig:
    """An armature built from a spec, the truth about it, and this test's own retarget onto it."""

    def __init__(self, bpy, name, spec, skeleton, rest_rotations, proportions, unit, world, rotation_modes=None):
        """``spec``: (bone, parent, where its head is, the joint it stands for or None), parents first; a head
        is a joint's name, ("between", a, b, t) or ("beyond", joint, from_joint, length in model units)."""
        self.skeleton = skeleton
        self.rest_rotations = rest_rotations  # (J, 3, 3) the skeleton's global rotations in the rig's rest pose
        scaled = Skeleton(
            skeleton.names,
            skeleton.parents,
            skeleton.offsets * np.array([proportions(n) for n in skeleton.names])[:, None],
        )
        local = rest_rotations.copy()
        local[1:] = np.swapaxes(rest_rotations[skeleton.parents[1:]], -1, -2) @ rest_rotations[1:]
        positions = forward_kinematics(local, np.zeros(3), scaled)[1]
        unscaled = forward_kinematics(local, np.zeros(3), skeleton)[1]
        positions[:, 1] -= positions[:, 1].min()  # feet on the floor
        # world units per model unit: the ratio of hip heights, as an animator would measure body size
        self.size = unit * positions[0, 1] / (unscaled[0, 1] - unscaled[:, 1].min())

        def at(joint):
            return positions[skeleton.index(joint)]

        def place(where):
            if isinstance(where, str):
                return at(where)
            if where[0] == "between":
                return (1 - where[3]) * at(where[1]) + where[3] * at(where[2])
            tip, base = at(where[1]), at(where[2])
            return tip + where[3] * (tip - base) / np.linalg.norm(tip - base)

        bpy.ops.object.armature_add()
        self.armature = armature = bpy.context.object
        armature.name = name
        armature.matrix_world = world.T.tolist()  # mathutils takes rows
        armature_from_world = np.linalg.inv(world)
        heads = {
            bone: armature_from_world[:3, :3] @ (C @ place(where) * unit) + armature_from_world[:3, 3]
            for bone, _, where, _ in spec
        }
        children = {}
        for bone, parent, _, _ in spec:
            children.setdefault(parent, []).append(bone)
        rng = np.random.default_rng(len(name))
        bpy.ops.object.mode_set(mode="EDIT")
        edit_bones = armature.data.edit_bones
        edit_bones.remove(edit_bones[0])
        for bone, parent, _, _ in spec:
            edit_bone = edit_bones.new(bone)
            edit_bone.head = heads[bone]
            if bone in children:
                edit_bone.tail = heads[children[bone][0]]
            else:
                direction = heads[bone] - heads[parent]
                edit_bone.tail = heads[bone] + 0.5 * direction
            edit_bone.roll = rng.uniform(-np.pi, np.pi)
            if parent:
                edit_bone.parent = edit_bones[parent]
        bpy.ops.object.mode_set(mode="OBJECT")
        bone_of_joint = {joint: bone for bone, _, _, joint in spec if joint}
        self.bones = [bone_of_joint[name] for name in skeleton.names]  # the truth the bone map should find
        self.order = [bone for bone, _, _, _ in spec]
        for bone, mode in (rotation_modes or {}).items():
            armature.pose.bones[bone].rotation_mode = mode
        self.world = world
        self.world_rotation = world[:3, :3] / np.cbrt(np.linalg.det(world[:3, :3]))
        self.rest = {bone.name: np.array(bone.matrix_local) for bone in armature.data.bones}

    def key_clip(self, bpy, clip: Motion, keyed: np.ndarray):
        """Poses the rig like the clip and keys each joint's bone where ``keyed`` (T, J): the bone's
        global rotation is its joint's global rotation relative to the rest pose, its parent's pose undone."""
        global_rotations, global_positions = forward_kinematics(
            R.quaternion_to_matrix(clip.local_quaternions), clip.root_positions, clip.skeleton
        )
        armature, pose_bones = self.armature, self.armature.pose.bones
        # armature-space rotation of each joint's bone: W^-1 C G_j G^A_j^-1 C^-1 W B_b
        change = (
            self.world_rotation.T
            @ C
            @ global_rotations
            @ np.swapaxes(self.rest_rotations, -1, -2)
            @ C.T
            @ self.world_rotation
        )
        target = {bone: change[:, joint] @ self.rest[bone][:3, :3] for joint, bone in enumerate(self.bones)}
        posed = {}
        for bone in self.order:
            parent = armature.data.bones[bone].parent
            rest = self.rest[bone][:3, :3]
            parent_rest = self.rest[parent.name][:3, :3] if parent else np.eye(3)
            parent_posed = posed[parent.name] if parent else np.eye(3)
            posed[bone] = target.get(bone, parent_posed @ parent_rest.T @ rest)
            if bone not in target:
                continue
            joint = self.bones.index(bone)
            local = R.remove_quaternion_sign_flips(
                R.matrix_to_quaternion(rest.T @ parent_rest @ np.swapaxes(parent_posed, -1, -2) @ posed[bone])
            )
            self._key_rotation(pose_bones[bone], local, np.flatnonzero(keyed[:, joint]))
        hips = self.bones[0]
        heads = (
            np.linalg.inv(self.world)
            @ np.concatenate(
                [self.size * global_positions[:, 0] @ C.T, np.ones((len(clip.root_positions), 1))], axis=1
            ).T
        )
        locations = (np.linalg.inv(self.rest[hips][:3, :3]) @ (heads[:3].T - self.rest[hips][:3, 3]).T).T
        for frame in np.flatnonzero(keyed[:, 0]):
            pose_bones[hips].location = locations[frame]
            pose_bones[hips].keyframe_insert("location", frame=int(frame) + 1)

    @staticmethod
    def _key_rotation(pose_bone, quaternions, frames):
        from mathutils import Quaternion

        previous = None
        for frame in frames:
            rotation = Quaternion(quaternions[frame])
            mode = pose_bone.rotation_mode
            if mode == "QUATERNION":
                pose_bone.rotation_quaternion = rotation
                pose_bone.keyframe_insert("rotation_quaternion", frame=int(frame) + 1)
            elif mode == "AXIS_ANGLE":
                axis, angle = rotation.to_axis_angle()
                pose_bone.rotation_axis_angle = (angle, *axis)
                pose_bone.keyframe_insert("rotation_axis_angle", frame=int(frame) + 1)
            else:
                previous = rotation.to_euler(mode, previous) if previous is not None else rotation.to_euler(mode)
                pose_bone.rotation_euler = previous
                pose_bone.keyframe_insert("rotation_euler", frame=int(frame) + 1)

    def read_back(self, bpy, num_frames) -> tuple[np.ndarray, np.ndarray]:
        """The rig's pose as Blender evaluates it on frames 1..num_frames, onto the model's skeleton through
        this test's rest alignment: root positions (T, 3) and local rotations (T, J, 4)."""
        scene = bpy.context.scene
        rotations = np.empty((num_frames, self.skeleton.num_joints, 3, 3))
        heads = np.empty((num_frames, 3))
        for frame in range(num_frames):
            scene.frame_set(frame + 1)
            for joint, bone in enumerate(self.bones):
                matrix = np.array(self.armature.pose.bones[bone].matrix)
                rotations[frame, joint] = matrix[:3, :3] @ self.rest[bone][:3, :3].T
                if joint == 0:
                    heads[frame] = (self.world @ np.append(matrix[:3, 3], 1.0))[:3]
        global_rotations = C.T @ self.world_rotation @ rotations @ self.world_rotation.T @ C @ self.rest_rotations
        local = global_rotations.copy()
        local[:, 1:] = np.swapaxes(global_rotations[:, self.skeleton.parents[1:]], -1, -2) @ global_rotations[:, 1:]
        return heads @ C / self.size, R.matrix_to_quaternion(local)


def _proportions(legs, arms, spine, head):
    def scale(joint):
        if joint.startswith(("UpperLeg", "LowerLeg", "Foot", "Toes")):
            return legs
        if joint.startswith(("UpperArm", "LowerArm", "Hand")):
            return arms
        if joint in ("Spine", "Chest"):
            return spine
        return head if joint in ("Neck", "Head") else 1.0

    return scale


MIXAMO_LIMBS = (
    ("Shoulder", "Shoulder"),
    ("Arm", "UpperArm"),
    ("ForeArm", "LowerArm"),
    ("Hand", "Hand"),
    ("UpLeg", "UpperLeg"),
    ("Leg", "LowerLeg"),
    ("Foot", "Foot"),
    ("ToeBase", "Toes"),
)


def mixamo_rig(bpy, skeleton, rename=None):
    """Mixamo as its FBX files import: armature space Y up in centimetres (object turned 90 degrees about X,
    scaled by 0.01), an A-pose, other proportions; ``rename`` gives some bones names of no convention."""
    place = {"Hips": "Hips", "Spine": "Spine", "Spine1": ("between", "Spine", "Chest", 0.5), "Spine2": "Chest",
             "Neck": "Neck", "Head": "Head", "HeadTop_End": ("beyond", "Head", "Neck", 15.0)}  # fmt: skip
    joint = {"Hips": "Hips", "Spine": "Spine", "Spine2": "Chest", "Neck": "Neck", "Head": "Head"}
    for side, s in (("Left", "L"), ("Right", "R")):
        for bone, model_joint in MIXAMO_LIMBS:
            place[side + bone] = joint[side + bone] = f"{model_joint}_{s}"
        place[f"{side}HandIndex1"] = ("beyond", f"Hand_{s}", f"LowerArm_{s}", 6.0)
        place[f"{side}HandThumb1"] = ("between", f"Hand_{s}", f"LowerArm_{s}", -0.15)
        place[f"{side}Toe_End"] = ("beyond", f"Toes_{s}", f"Foot_{s}", 6.0)
    spec_names, _ = _mixamo_names(prefix="")
    rename = rename or {}
    name = {bone: rename.get(bone, f"mixamorig:{bone}") for bone, _ in spec_names}
    spec = [(name[bone], name[parent] if parent else None, place[bone], joint.get(bone)) for bone, parent in spec_names]
    world = np.eye(4)
    world[:3, :3] = 0.01 * R.axis_angle_to_matrix(np.array([np.pi / 2, 0.0, 0.0]))
    return DrivenRig(
        bpy, "Mixamo", spec, skeleton, rest_pose(skeleton, 45.0, -90.0), _proportions(1.15, 0.9, 1.1, 1.2), 0.01, world
    )


def rigify_rig(bpy, skeleton):
    """Rigify's deform bones in metres, T-pose, twist segments, extra spine/neck bones, other rotation modes."""
    place = {"DEF-spine": "Hips", "DEF-spine.001": "Spine", "DEF-spine.002": ("between", "Spine", "Chest", 0.5),
             "DEF-spine.003": "Chest", "DEF-spine.004": "Neck", "DEF-spine.005": ("between", "Neck", "Head", 0.5),
             "DEF-spine.006": "Head"}  # fmt: skip
    joint = {
        "DEF-spine": "Hips",
        "DEF-spine.001": "Spine",
        "DEF-spine.003": "Chest",
        "DEF-spine.004": "Neck",
        "DEF-spine.006": "Head",
    }
    for s in "LR":
        chain = (
            ("thigh", "UpperLeg", "LowerLeg"),
            ("shin", "LowerLeg", "Foot"),
            ("upper_arm", "UpperArm", "LowerArm"),
            ("forearm", "LowerArm", "Hand"),
        )
        for bone, model_joint, next_joint in chain:
            place[f"DEF-{bone}.{s}"] = joint[f"DEF-{bone}.{s}"] = f"{model_joint}_{s}"
            place[f"DEF-{bone}.{s}.001"] = ("between", f"{model_joint}_{s}", f"{next_joint}_{s}", 0.5)
        for bone, model_joint in (("foot", "Foot"), ("toe", "Toes"), ("shoulder", "Shoulder"), ("hand", "Hand")):
            place[f"DEF-{bone}.{s}"] = joint[f"DEF-{bone}.{s}"] = f"{model_joint}_{s}"
        place[f"DEF-pelvis.{s}"] = ("between", "Hips", f"UpperLeg_{s}", 0.6)
        place[f"DEF-breast.{s}"] = ("between", "Chest", f"Shoulder_{s}", 0.5)
    spec_names, _ = _rigify_names()
    spec = [(bone, parent, place[bone], joint.get(bone)) for bone, parent in spec_names]
    modes = {"DEF-spine.001": "XYZ", "DEF-forearm.L": "YXZ", "DEF-thigh.R": "AXIS_ANGLE", "DEF-spine": "ZXY"}
    return DrivenRig(
        bpy,
        "Rigify",
        spec,
        skeleton,
        rest_pose(skeleton, 0.0, 180.0),
        _proportions(1.05, 1.1, 0.95, 1.0),
        0.01,
        np.eye(4),
        modes,
    )


RIGS = {
    "mixamo": ("dataset-2_walk-turn-left_normal_005.bvh", mixamo_rig),
    "rigify": ("dataset-2_wave-both-hands_normal_005.bvh", rigify_rig),
}


def snapshot(armature):
    """Every key of the armature's action: (data_path, index) -> (frames and values (K, 2), types (K,))."""
    from blender_addon import keys

    result = {}
    for fcurve in keys.action_fcurves(armature):
        points = fcurve.keyframe_points
        coordinates = np.empty(2 * len(points))
        points.foreach_get("co", coordinates)
        kinds = np.empty(len(points), dtype=np.int32)
        points.foreach_get("type", kinds)
        result[(fcurve.data_path, fcurve.array_index)] = (coordinates.reshape(-1, 2), kinds)
    return result


def assert_keys_kept(before, after):
    """The rig's own keys are all still there, with their frames and values, as keyframes."""
    assert before.keys() <= after.keys()
    for channel, (coordinates, kinds) in before.items():
        new_coordinates, new_kinds = after[channel]
        kept = np.isin(new_coordinates[:, 0], coordinates[:, 0])
        np.testing.assert_array_equal(new_coordinates[kept], coordinates, err_msg=str(channel))
        np.testing.assert_array_equal(new_kinds[kept], kinds, err_msg=str(channel))


def fill_and_compare(bpy, rig: DrivenRig, clip: Motion, keyed: np.ndarray, method):
    """Fills the rig's gaps; returns the mean and largest joint-angle difference (degrees) on the filled
    frames between the rig's fill, read back onto the model's skeleton, and the fill of the clip itself."""
    from blender_addon import bone_map, fill

    scene = bpy.context.scene
    assert bone_map.map_joints_to_bones(method.skeleton, rig.armature) == rig.bones
    # what the model sees is the clip itself: the rest alignment recovers the rig's rest pose
    data = fill.read_armature_motion(rig.armature, scene, method)
    np.testing.assert_array_equal(data.known, keyed)
    assert angles_between(data.motion.local_quaternions[keyed], clip.local_quaternions[keyed]).max() < 0.05
    np.testing.assert_allclose(data.motion.root_positions[keyed[:, 0]], clip.root_positions[keyed[:, 0]], atol=0.05)

    before = snapshot(rig.armature)
    report = fill.fill_gaps(rig.armature, scene, method=method)
    assert report.bones == (0 if report.kept_curves else 21)  # kept curves: nothing keyed
    after = snapshot(rig.armature)
    assert_keys_kept(before, after)
    assert {path.split('"')[1] for path, _ in after} == set(rig.bones)  # bones for no joint are left alone

    root_positions, local = rig.read_back(bpy, NUM_FRAMES)
    # the same motion, keys and curves to fall back on: what the rig reads is checked against the clip above
    expected = engine.fill_motion(data.motion, keyed, method, data.curves)
    differences = angles_between(local, expected.local_quaternions)[~keyed]
    np.testing.assert_allclose(root_positions, expected.root_positions, atol=0.1)  # centimetres
    return differences.mean(), differences.max()


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.parametrize("method_name", METHODS)
@pytest.mark.parametrize("rig_name", RIGS)
def test_fill_on_a_rig_matches_the_fill_on_the_model_skeleton(addon, empty_blend, bandai_dir, rig_name, method_name):
    clip_name, build = RIGS[rig_name]
    clip = load_clip(bandai_dir, clip_name)
    method = load_method(method_name, clip.skeleton)
    rig = build(empty_blend, clip.skeleton)
    keyed = np.zeros((NUM_FRAMES, 21), dtype=bool)
    keyed[::10] = True
    rig.key_clip(empty_blend, clip, keyed)
    mean, largest = fill_and_compare(empty_blend, rig, clip, keyed, method)
    print(f"{rig_name}, {method_name}: mean joint-angle difference {mean:.5f} degrees (largest {largest:.5f})")
    assert mean < 2.0


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.parametrize("method_name", METHODS)
def test_fill_with_only_some_bones_keyed_on_a_frame(addon, empty_blend, bandai_dir, method_name):
    clip_name, build = RIGS["mixamo"]
    clip = load_clip(bandai_dir, clip_name)
    method = load_method(method_name, clip.skeleton)
    rig = build(empty_blend, clip.skeleton)
    frames = np.arange(NUM_FRAMES)
    keyed = np.zeros((NUM_FRAMES, 21), dtype=bool)
    for joint, name in enumerate(clip.skeleton.names):
        step = (
            10
            if "Leg" in name or "Foot" in name or "Toes" in name or name == "Hips"
            else 8
            if "Arm" in name or "Hand" in name
            else 15
        )
        keyed[:, joint] = (frames % step == 0) | (frames == NUM_FRAMES - 1)
    keyed[60, clip.skeleton.index("Hand_L")] = True  # a lone key on one bone
    rig.key_clip(empty_blend, clip, keyed)
    mean, largest = fill_and_compare(empty_blend, rig, clip, keyed, method)
    print(f"some bones keyed, {method_name}: mean joint-angle difference {mean:.5f} degrees (largest {largest:.5f})")
    assert mean < 2.0


@pytest.mark.blender
@pytest.mark.real_data
def test_too_few_core_joints_are_reported_and_the_bone_map_fixes_it(addon, empty_blend, bandai_dir, tmp_path):
    """The bone map's mechanics on the model's code path (:class:`SkeletonInterpolation`: the map, not the
    model's poses, is under test); Detect Bone Map uses the shipped model's joints."""
    from blender_addon import fill

    bpy = empty_blend
    clip = load_clip(bandai_dir, RIGS["mixamo"][0])
    method = SkeletonInterpolation(clip.skeleton)
    custom = {"LeftUpLeg": "Bein_oben.links", "LeftLeg": "Bein_unten.links", "LeftFoot": "Fuss.links"}
    rig = mixamo_rig(bpy, clip.skeleton, rename=custom)
    keyed = np.zeros((NUM_FRAMES, 21), dtype=bool)
    keyed[::20] = True
    rig.key_clip(bpy, clip, keyed)
    before = snapshot(rig.armature)
    with pytest.raises(
        fill.MotionMAEError,
        match=r"Only 18 of the model's 21 joints .* UpperLeg_L, LowerLeg_L: .* or choose Spline Interpolation$",
    ):
        fill.fill_gaps(rig.armature, bpy.context.scene, method=method)
    after = snapshot(rig.armature)
    assert after.keys() == before.keys()
    for channel, (coordinates, _) in before.items():
        np.testing.assert_array_equal(after[channel][0], coordinates)

    assert bpy.types.VIEW3D_PT_motionmae_bone_map.bl_parent_id == "VIEW3D_PT_motionmae"
    assert bpy.ops.motionmae.detect_bone_map() == {"FINISHED"}
    entries = {entry.joint: entry for entry in rig.armature.data.motionmae_bone_map}
    assert list(entries) == list(bone_names.BANDAI_NAMCO_2_JOINTS)
    assert entries["Hips"].bone == "mixamorig:Hips" and entries["UpperLeg_L"].bone == ""
    for joint, bone in (("UpperLeg_L", "LeftUpLeg"), ("LowerLeg_L", "LeftLeg"), ("Foot_L", "LeftFoot")):
        entries[joint].bone = custom[bone]
    path = tmp_path / "mapped.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    armature = bpy.data.objects["Mixamo"]
    assert armature.data.motionmae_bone_map[bone_names.BANDAI_NAMCO_2_JOINTS.index("Foot_L")].bone == "Fuss.links"
    report = fill.fill_gaps(armature, bpy.context.scene, method=method)  # mapped: no longer refused
    assert report.gaps == (NUM_FRAMES - 1) // 20 and (report.kept_curves or report.bones == 21)

    armature.data.motionmae_bone_map[0].bone = ""  # the map says: no bone for the hips
    with pytest.raises(fill.MotionMAEError, match="No bone of 'Mixamo' maps to the model's root joint 'Hips': pick"):
        fill.fill_gaps(armature, bpy.context.scene, method=method)
    armature.data.motionmae_bone_map[0].bone = "no such bone"
    with pytest.raises(fill.MotionMAEError, match="gives joint Hips the bone 'no such bone', which it does not have"):
        fill.fill_gaps(armature, bpy.context.scene, method=method)
