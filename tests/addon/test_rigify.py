"""Fill Gaps and Predict Continuation on the rig Rigify generates, its controls keyed (issue 21).

A Bandai-Namco-2 test clip is carried onto the generated rig's controls
(the rig benchmark's ``rigify`` variant: the limbs in FK; ``rigify_ik``: the
limbs in IK as Rigify makes them, the left arm with its pole; a key on every
frame so that the deform bones move as the mocap's joints do); the
animator's keys are every 10th of them. The fill must key the controls the
animator keys (the deform bones have no keys of their own), keep the
animator's keys, and bring the deform bones closer to the mocap than
Blender's own curves through the same keys; a limb between IK and FK is
refused with nothing changed.
"""

import numpy as np
import pytest

from tests.addon.test_bone_map_blender import skip_where_blender_crashes_at_exit

CLIP = "dataset-2_walk_normal_005"
FRAMES = 121  # 13 keys: enough held out of the take for the model to show it does better (engine.FRAMES_TO_TELL)
K = 10


def _variant(bpy_module, bandai_dir, variant: str):
    """(the generated rig keyed on every frame, its ground-truth action, the model, the frames, the scored
    bones): each test fills a thinned copy of the ground truth."""
    skip_where_blender_crashes_at_exit(bpy_module, "Rigify")
    from blender_addon import fill, keys, rig_benchmark

    model = fill.resolve_method("")
    if isinstance(model, str):
        pytest.skip("this checkout ships no weights (motionmae_core/weights/*.npz)")
    clip = rig_benchmark.Clip("walk", bandai_dir / f"{CLIP}.bvh", variant)
    source = rig_benchmark.import_clip(clip)
    first, last = rig_benchmark.key_span(keys.action_fcurves(source), FRAMES)
    rig = rig_benchmark.make_variant(clip, source, keys.action_fcurves(source), first, last)
    return rig, rig.animation_data.action, model, np.arange(first, last + 1), rig_benchmark.scored_rig(rig, model)


@pytest.fixture(scope="module")
def rigify_take(addon, bpy_module, bandai_dir):
    """The rig with its limbs in FK, made once."""
    return _variant(bpy_module, bandai_dir, "rigify")


@pytest.fixture(scope="module")
def rigify_ik_take(addon, bpy_module, bandai_dir, rigify_take):
    """The rig with its limbs in IK, made once (after the FK rig, which it deletes)."""
    import bpy

    bpy.data.objects.remove(rigify_take[0])
    return _variant(bpy_module, bandai_dir, "rigify_ik")


@pytest.fixture(scope="module")
def addon(bpy_module):
    import blender_addon

    blender_addon.register()
    yield
    blender_addon.unregister()


def _control_keys(rig):
    from blender_addon import keys

    return {
        (fcurve.data_path, fcurve.array_index): [tuple(point.co) for point in fcurve.keyframe_points]
        for fcurve in keys.action_fcurves(rig)
    }


def _quaternion_keys_flip(rig) -> list[str]:
    """The controls whose quaternion keys change sign from one key to the next (a curve through such keys
    swings through a wrong rotation)."""
    keyed = _control_keys(rig)
    flipping = []
    for path in {path for path, _ in keyed if path.endswith("rotation_quaternion")}:
        values = np.array([[point[1] for point in keyed[(path, i)]] for i in range(4)]).T
        if np.any((values[1:] * values[:-1]).sum(axis=1) < 0):
            flipping.append(path)
    return sorted(flipping)


def _thinned(rig, truth, frames):
    """The animator's keys: a copy of the ground truth keyed every K-th frame, assigned to the rig and posed."""
    import bpy

    from blender_addon import rig_benchmark

    key_frames = rig_benchmark.animator_key_frames(int(frames[0]), int(frames[-1]), K)
    action = rig_benchmark._thinned_copy(truth, rig, key_frames, "BEZIER")
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    return action, np.isin(frames, key_frames)


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_fill_gaps_keys_the_fk_controls_and_beats_blenders_curves(rigify_take, bpy_module):
    from blender_addon import fill, rig_benchmark

    rig, truth_action, model, frames, scored = rigify_take
    assert scored.bones[0] == "DEF-spine" and len(scored.bones) == 21  # scored on the deform bones
    truth = rig_benchmark.evaluate_pose(rig, truth_action, frames, scored)
    assert _quaternion_keys_flip(rig) == []
    action, keyed = _thinned(rig, truth_action, frames)
    scored.hip_height = rig_benchmark.body_size(truth, scored)
    bezier = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    before = _control_keys(rig)

    told = []
    report = fill.fill_gaps(rig, bpy_module.context.scene, method=model, progress=told.append)
    assert len(told) > 2 and told == sorted(told) and told[-1] == pytest.approx(1.0)  # the keying tells it too
    assert report.gaps == (FRAMES - 1) // K and report.bones == 21 and not report.kept_curves
    after = _control_keys(rig)
    assert {path for path, _ in after} == {path for path, _ in before}  # the same controls, no deform bone
    for channel, points in before.items():
        assert set(points) <= set(after[channel])  # every animator's key as it was
        assert len(after[channel]) == FRAMES  # and a key on every frame between
    assert _quaternion_keys_flip(rig) == []
    filled = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    model_error = rig_benchmark.frame_errors(filled, truth, scored.hip_height)[~keyed].mean()
    bezier_error = rig_benchmark.frame_errors(bezier, truth, scored.hip_height)[~keyed].mean()
    assert model_error < 0.6 * bezier_error


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_predict_continuation_keys_the_fk_controls_after_the_last_key(rigify_take, bpy_module):
    from blender_addon import fill

    rig, truth_action, model, frames, _ = rigify_take
    _thinned(rig, truth_action, frames)
    report = fill.predict_continuation(rig, bpy_module.context.scene, num_frames=8, method=model)
    assert report.predicted and report.frames == 8 and report.bones == 21
    last = max(frame for points in _control_keys(rig).values() for frame, _ in points)
    assert last == frames[-1] + 8


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_a_limb_between_ik_and_fk_is_refused_and_nothing_changes(rigify_take, bpy_module):
    from blender_addon import fill

    rig, truth_action, model, frames, _ = rigify_take
    rig.pose.bones["upper_arm_parent.L"]["IK_FK"] = 0.5  # the left arm half in IK
    try:
        _thinned(rig, truth_action, frames)
        before = _control_keys(rig)
        poses = {bone.name: np.array(bone.matrix_basis) for bone in rig.pose.bones}
        with pytest.raises(fill.MotionMAEError, match=r"upper_arm_parent\.L .* between IK and FK \(IK-FK 0\.50\)"):
            fill.fill_gaps(rig, bpy_module.context.scene, method=model)
    finally:
        rig.pose.bones["upper_arm_parent.L"]["IK_FK"] = 1.0
    assert _control_keys(rig) == before
    for bone in rig.pose.bones:
        np.testing.assert_allclose(np.array(bone.matrix_basis), poses[bone.name], atol=1e-6)


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_an_animated_ik_fk_switch_is_refused_and_nothing_changes(rigify_take, bpy_module):
    from blender_addon import fill, keys

    rig, truth_action, model, frames, _ = rigify_take
    _thinned(rig, truth_action, frames)
    switch = rig.pose.bones["thigh_parent.R"]
    switch.keyframe_insert('["IK_FK"]', frame=int(frames[0]))
    try:
        before = _control_keys(rig)
        with pytest.raises(fill.MotionMAEError, match=r"IK-FK switch of 'rig' on thigh_parent\.R is animated"):
            fill.fill_gaps(rig, bpy_module.context.scene, method=model)
        assert _control_keys(rig) == before
    finally:
        fcurves = keys.action_fcurves(rig)
        fcurves.remove(fcurves.find(switch.path_from_id('["IK_FK"]')))


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_a_bone_map_onto_controls_is_refused_with_what_to_map(rigify_take, bpy_module):
    """The deform bones carry the motion the fill reads: a joint mapped by hand onto a control is refused,
    saying to map the deform bones, with nothing keyed."""
    from blender_addon import fill

    rig, truth_action, model, frames, _ = rigify_take
    _thinned(rig, truth_action, frames)
    entry = rig.data.motionmae_bone_map.add()
    entry.joint, entry.bone = "Hips", "torso"
    try:
        before = _control_keys(rig)
        with pytest.raises(
            fill.MotionMAEError, match=r"'torso' is not a deform bone; map the model's joints to its DEF"
        ):
            fill.fill_gaps(rig, bpy_module.context.scene, method=model)
        assert _control_keys(rig) == before
    finally:
        rig.data.motionmae_bone_map.clear()


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_what_each_fk_control_carries_is_read_off_the_rig_and_sets_their_order(rigify_take, bpy_module):
    """The FK controls are set in one evaluation, each after those that carry it: what a control carries is
    found by turning it a little and letting Blender evaluate the rig, which is left as it was."""
    from blender_addon import rigify

    rig = rigify_take[0]
    controls = ["hand_fk.L", "forearm_fk.L", "upper_arm_fk.L", "spine_fk"]
    bones = ["DEF-hand.L", "ORG-forearm.L", "ORG-upper_arm.L", "DEF-spine", "DEF-hand.R"]
    poses = {bone.name: [tuple(row) for row in bone.matrix_basis] for bone in rig.pose.bones}
    carried = rigify._carried(rig, controls, bones)
    assert {bone.name: [tuple(row) for row in bone.matrix_basis] for bone in rig.pose.bones} == poses
    assert carried["upper_arm_fk.L"] == {
        "upper_arm_fk.L",
        "forearm_fk.L",
        "hand_fk.L",
        "ORG-upper_arm.L",
        "ORG-forearm.L",
        "DEF-hand.L",
    }
    assert carried["forearm_fk.L"] == {"forearm_fk.L", "hand_fk.L", "ORG-forearm.L", "DEF-hand.L"}
    assert carried["hand_fk.L"] == {"hand_fk.L", "DEF-hand.L"}
    assert carried["spine_fk"] == {"spine_fk", "DEF-spine"}  # the pelvis hangs from the torso, carrying no arm
    assert rigify._order(controls, carried) == ["upper_arm_fk.L", "spine_fk", "forearm_fk.L", "hand_fk.L"]


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_fill_gaps_in_ik_keys_the_ik_controls_and_beats_blenders_curves(rigify_ik_take, bpy_module):
    """Rigify makes its limbs in IK: there the fill keys the hands' and feet's controls, each limb's plane
    (the left arm's pole) and the toes', and no FK control of a limb."""
    from blender_addon import fill, rig_benchmark

    rig, truth_action, model, frames, scored = rigify_ik_take
    truth = rig_benchmark.evaluate_pose(rig, truth_action, frames, scored)
    action, keyed = _thinned(rig, truth_action, frames)
    scored.hip_height = rig_benchmark.body_size(truth, scored)
    bezier = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    before = _control_keys(rig)
    ik_controls = {"hand_ik.L", "hand_ik.R", "foot_ik.L", "foot_ik.R", "toe_ik.L", "toe_ik.R"}
    ik_controls |= {"upper_arm_ik_target.L", "upper_arm_ik.R", "thigh_ik.L", "thigh_ik.R"}
    assert {path.split('"')[1] for path, _ in before} >= ik_controls
    limb_fk = ("upper_arm_fk", "forearm_fk", "hand_fk", "thigh_fk", "shin_fk", "foot_fk", "toe_fk")
    assert not any(control in path for path, _ in before for control in limb_fk)

    report = fill.fill_gaps(rig, bpy_module.context.scene, method=model)
    assert report.gaps == (FRAMES - 1) // K and report.bones == 21 and not report.kept_curves
    after = _control_keys(rig)
    assert set(after) == set(before)  # the same channels: no FK control of a limb, no deform bone
    for channel, points in before.items():
        assert set(points) <= set(after[channel])  # every animator's key as it was
        assert len(after[channel]) == FRAMES
    assert _quaternion_keys_flip(rig) == []
    filled = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    model_error = rig_benchmark.frame_errors(filled, truth, scored.hip_height)[~keyed].mean()
    bezier_error = rig_benchmark.frame_errors(bezier, truth, scored.hip_height)[~keyed].mean()
    assert model_error < 0.8 * bezier_error  # 0.65x measured


@pytest.mark.blender
@pytest.mark.real_data
@pytest.mark.slow
def test_selected_bones_only_keys_the_selected_ik_limb_and_leaves_the_rest_of_the_rig(rigify_ik_take, bpy_module):
    """Only the left hand's IK control selected: the left arm's controls get keys (its hand, its pole, its
    chain's scale), every other channel keeps its keys, and the rest of the rig moves as before."""
    from blender_addon import fill, rig_benchmark
    from tests.addon.test_addon_fill import select_bone

    rig, truth_action, model, frames, scored = rigify_ik_take
    action, _ = _thinned(rig, truth_action, frames)
    scored.hip_height = 1.0
    before_pose = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    before = _control_keys(rig)
    for pose_bone in rig.pose.bones:
        select_bone(pose_bone, pose_bone.name == "hand_ik.L")
    try:
        fill.fill_gaps(rig, bpy_module.context.scene, method=model, selected_bones_only=True)
    finally:
        for pose_bone in rig.pose.bones:
            select_bone(pose_bone, False)
    after = _control_keys(rig)
    changed = {path for path, component in after if after[path, component] != before[path, component]}
    assert changed == {
        'pose.bones["hand_ik.L"].location',
        'pose.bones["hand_ik.L"].rotation_quaternion',
        'pose.bones["upper_arm_ik_target.L"].location',
        'pose.bones["upper_arm_ik.L"].scale',
    }
    filled_pose = rig_benchmark.evaluate_pose(rig, action, frames, scored)
    moved = np.linalg.norm(filled_pose.positions - before_pose.positions, axis=-1).max(axis=0)
    left_arm = np.isin(scored.bones, ["DEF-forearm.L", "DEF-hand.L"])  # their heads: the elbow and the wrist
    assert left_arm.sum() == 2 and moved[left_arm].min() > 1e-3
    np.testing.assert_allclose(moved[~left_arm], 0.0, atol=1e-5)
