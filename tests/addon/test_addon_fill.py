"""The add-on in real Blender: Fill Gaps and Predict Continuation on a Bandai-Namco-2 test clip
imported with Blender's own BVH importer, keyed as an animator's blocking would be.

Each test names the method it runs: on the clip, the default (the shipped
model), checked against ``engine.fill_motion`` with the same model; on
hand-built armatures whose bones are no model joints ('Bone', 'Child'),
Interpolation, as an animator would choose there.

bpy and the add-on are imported inside the tests: the bpy_module fixture must
first point Blender at a throwaway user configuration.
"""

import numpy as np
import pytest

from motionmae_core.motion import bvh, engine, skeleton

pytestmark = pytest.mark.blender

CLIP = "dataset-2_walk_normal_005.bvh"  # a test-split file (005 % 5 == 0), 267 frames
EVERY_TENTH = np.arange(1, 102, 10)  # Blender frames 1, 11, ..., 101


@pytest.fixture(scope="module")
def addon(bpy_module):
    import blender_addon

    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


@pytest.fixture(scope="module")
def shipped_model(addon):
    """The model the operators run by default."""
    from blender_addon import fill

    method = fill.resolve_method("")
    if isinstance(method, str):
        pytest.skip("this checkout ships no weights (motionmae_core/weights/*.npz)")
    return method


@pytest.fixture
def clip_path(bandai_dir):
    path = bandai_dir / CLIP
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return path


def import_clip(bpy, path, rotate_mode="QUATERNION"):
    import addon_utils  # on the path once bpy is imported

    addon_utils.enable("io_anim_bvh")
    bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode=rotate_mode, update_scene_fps=True)
    return bpy.context.object


def block(armature, frames):
    """Keeps only the keys on ``frames``, with the Bezier, auto-clamped handles of an animator's keys."""
    from blender_addon import keys

    keys.keep_keys(keys.action_fcurves(armature), np.asarray(frames), keys.KeyStyle())


def fcurves_of(armature):
    from blender_addon import keys

    return keys.action_fcurves(armature)


def snapshot(armature):
    """Every key of the armature's action: (data_path, index) -> {attribute: array}."""
    result = {}
    for fcurve in fcurves_of(armature) or ():
        points = fcurve.keyframe_points
        state = {}
        for attribute, width, dtype in (
            ("co", 2, np.float64),
            ("handle_left", 2, np.float64),
            ("handle_right", 2, np.float64),
            ("interpolation", 1, np.int32),
            ("handle_left_type", 1, np.int32),
            ("handle_right_type", 1, np.int32),
            ("type", 1, np.int32),
        ):
            values = np.empty(width * len(points), dtype=dtype)
            points.foreach_get(attribute, values)
            state[attribute] = values.reshape(len(points), width)
        result[(fcurve.data_path, fcurve.array_index)] = state
    return result


def assert_same_keys(before, after):
    assert before.keys() == after.keys()
    for channel, state in before.items():
        for attribute, values in state.items():
            np.testing.assert_array_equal(after[channel][attribute], values, err_msg=f"{channel} {attribute}")


def assert_original_keys_kept(before, after):
    """Every old key is still there, unmoved and unchanged; only automatic handles may follow new neighbours."""
    for channel, state in before.items():
        new = after[channel]
        old_rows = np.isin(new["co"][:, 0], state["co"][:, 0])
        assert old_rows.sum() == len(state["co"]), channel
        for attribute in ("co", "interpolation", "handle_left_type", "handle_right_type", "type"):
            np.testing.assert_array_equal(new[attribute][old_rows], state[attribute], err_msg=f"{channel} {attribute}")
        if len(new["co"]) == len(state["co"]):  # a channel that got no keys is untouched, handles and all
            assert_same_keys({channel: state}, {channel: new})


def new_key_frames(before, after, channel):
    return sorted(set(after[channel]["co"][:, 0]) - set(before[channel]["co"][:, 0]))


def run_operator(bpy, name, **settings):
    for key, value in settings.items():
        setattr(bpy.context.scene.motionmae, key, value)
    # 'EXEC_DEFAULT', True: run as the UI does, with the operator's own undo push
    return getattr(bpy.ops.motionmae, name)("EXEC_DEFAULT", True)


def quaternion_path(bone):
    return f'pose.bones["{bone}"].rotation_quaternion'


@pytest.mark.real_data
def test_read_keys_match_the_bvh_forward_kinematics(addon, empty_blend, clip_path):
    """The pose -> joints conversion of interpolation, on the armature's own bones, is exact: FK of what the
    add-on reads equals the BVH's global positions."""
    from blender_addon import fill

    armature = import_clip(empty_blend, clip_path)
    block(armature, np.arange(1, 61))
    data = fill.read_armature_motion(armature, empty_blend.context.scene, "interpolation")
    reference = bvh.read_bvh(clip_path)
    assert data.motion.skeleton.names == reference.skeleton.names  # joint_Root folded away, as read_bvh does
    np.testing.assert_allclose(data.motion.skeleton.offsets[1:], reference.skeleton.offsets[1:], atol=1e-4)
    np.testing.assert_allclose(
        np.abs((data.motion.local_quaternions * reference.local_quaternions[:60]).sum(-1)), 1.0, atol=1e-6
    )
    positions = skeleton.forward_kinematics_quaternion(
        data.motion.local_quaternions, data.motion.root_positions, reference.skeleton
    )[1]
    np.testing.assert_allclose(positions, reference.global_positions()[:60], atol=2e-4)  # centimetres, float32 keys
    assert data.known.all() and data.first_frame == 1


def fill_and_compare_with_engine(bpy, armature, keyed_frames):
    """Fills all gaps with the default method; returns (before, after) snapshots after checking the result
    against the engine's fill with the same method."""
    from blender_addon import fill

    scene = bpy.context.scene
    method = fill.resolve_method("")  # what the operator runs: the shipped model, when there is one
    data = fill.read_armature_motion(armature, scene, method)
    expected = engine.fill_motion(data.motion, data.known, method, data.curves)
    before = snapshot(armature)
    assert run_operator(bpy, "fill_gaps", method="MODEL", scope="ALL") == {"FINISHED"}
    after = snapshot(armature)
    assert_original_keys_kept(before, after)

    filled = fill.read_armature_motion(armature, scene, method)
    assert filled.keyed.all()  # every frame between the first and last key now has a key on every bone
    unknown = ~data.known
    np.testing.assert_allclose(filled.motion.local_quaternions[unknown], expected.local_quaternions[unknown], atol=1e-4)
    # Blender keeps keys in float32: root locations some metres from the origin come back to ~1e-4 cm
    np.testing.assert_allclose(
        filled.motion.root_positions[unknown[:, 0]], expected.root_positions[unknown[:, 0]], atol=1e-3
    )
    new_frames = new_key_frames(before, after, (quaternion_path("Hips"), 0))
    assert new_frames == sorted(set(range(int(keyed_frames[0]), int(keyed_frames[-1]) + 1)) - set(keyed_frames))
    # the non-root bones' location keys and the static joint_Root are not the model's: left alone
    assert_same_keys(
        {k: v for k, v in before.items() if "joint_Root" in k[0] or ("Spine" in k[0] and "location" in k[0])},
        {k: v for k, v in after.items() if "joint_Root" in k[0] or ("Spine" in k[0] and "location" in k[0])},
    )
    return before, after


@pytest.mark.real_data
def test_fill_every_tenth_frame_matches_engine_and_undoes_in_one_step(addon, empty_blend, clip_path):
    bpy = empty_blend
    armature = import_clip(bpy, clip_path)
    block(armature, EVERY_TENTH)
    bpy.ops.ed.undo_push(message="blocking")
    bpy.context.scene.frame_current = 42
    bpy.ops.ed.undo_push(message="a later step")
    before, _ = fill_and_compare_with_engine(bpy, armature, EVERY_TENTH)

    name = armature.name
    bpy.ops.ed.undo()  # reloads the data: references from before it are stale
    restored = bpy.data.objects[name]
    assert bpy.context.scene.frame_current == 42  # one undo went back exactly one step: the fill
    assert_same_keys(before, snapshot(restored))


@pytest.mark.real_data
def test_the_fill_tells_its_progress_up_to_all_of_it(addon, empty_blend, clip_path, shipped_model, monkeypatch):
    """What the operators show in Blender's progress cursor: the share of the model's windows filled,
    after each batch of them (here of 4, so that this take's 9 windows take several)."""
    from blender_addon import fill
    from motionmae_core.motion import engine

    monkeypatch.setattr(engine, "WINDOWS_PER_BATCH", 4)

    armature = import_clip(empty_blend, clip_path)
    block(armature, [*range(1, 268, 10), 267])
    told = []
    fill.fill_gaps(armature, empty_blend.context.scene, method=shipped_model, progress=told.append)
    assert len(told) > 1 and told == sorted(told) and told[-1] == pytest.approx(1.0)


@pytest.mark.real_data
def test_fill_a_thirty_frame_gap_after_ten_keyed_frames(addon, empty_blend, clip_path):
    keyed_frames = np.concatenate([np.arange(1, 11), [41]])
    armature = import_clip(empty_blend, clip_path)
    block(armature, keyed_frames)
    before, after = fill_and_compare_with_engine(empty_blend, armature, keyed_frames)
    assert new_key_frames(before, after, (quaternion_path("Hand_L"), 2)) == list(range(11, 41))


@pytest.mark.real_data
def test_fill_euler_bones_keeps_curves_continuous(addon, empty_blend, clip_path):
    """Bones in the BVH's own ZXY Euler mode get Euler keys of the default method's fill, each compatible
    with its neighbours."""
    from blender_addon import fill

    bpy = empty_blend
    armature = import_clip(bpy, clip_path, rotate_mode="NATIVE")
    assert armature.pose.bones["Hips"].rotation_mode == "ZXY"
    block(armature, EVERY_TENTH)
    method = fill.resolve_method("")
    data = fill.read_armature_motion(armature, bpy.context.scene, method)
    expected = engine.fill_motion(data.motion, data.known, method, data.curves)
    assert run_operator(bpy, "fill_gaps", method="MODEL") == {"FINISHED"}
    filled = fill.read_armature_motion(armature, bpy.context.scene, method)
    np.testing.assert_allclose(
        np.abs((filled.motion.local_quaternions * expected.local_quaternions).sum(-1)), 1.0, atol=1e-6
    )
    for values in (rotation.values for rotation in filled.take.rotations):
        assert np.abs(np.diff(values, axis=0)).max() < 1.0  # radians per frame: no wrap-around jumps


@pytest.mark.real_data
def test_predict_continuation_with_the_model_writes_after_the_last_key_only(
    addon, empty_blend, clip_path, shipped_model
):
    """The shipped model continues the walk for 15 frames: keys after the last key only, the engine's
    prediction, every existing key left as it was."""
    from blender_addon import fill

    bpy = empty_blend
    scene = bpy.context.scene
    armature = import_clip(bpy, clip_path)
    block(armature, np.arange(1, 42, 10))
    data = fill.read_armature_motion(armature, scene, shipped_model, extra_frames=15)
    expected = engine.fill_motion(data.motion, data.known, shipped_model)
    before = snapshot(armature)
    assert run_operator(bpy, "predict_continuation", method="MODEL", prediction_frames=15) == {"FINISHED"}
    after = snapshot(armature)
    assert_original_keys_kept(before, after)  # automatic handles may follow the new keys (auto smoothing)
    model_channels = {(quaternion_path(bone), i) for bone in data.bones for i in range(4)}
    model_channels |= {('pose.bones["Hips"].location', i) for i in range(3)}
    for channel in before:
        assert new_key_frames(before, after, channel) == (list(range(42, 57)) if channel in model_channels else [])
    # no key between the old keys: the gaps stay for the animator
    assert len(after[(quaternion_path("Spine"), 1)]["co"]) == 5 + 15

    predicted = fill.read_armature_motion(armature, scene, shipped_model)
    assert predicted.num_frames == data.num_frames and predicted.keyed[41:].all()
    np.testing.assert_allclose(predicted.motion.local_quaternions[41:], expected.local_quaternions[41:], atol=1e-4)
    np.testing.assert_allclose(predicted.motion.root_positions[41:], expected.root_positions[41:], atol=1e-3)
    # the walk goes on, where interpolation would hold the last pose
    assert np.linalg.norm(expected.root_positions[-1] - expected.root_positions[40]) > 10.0  # centimetres


@pytest.mark.real_data
def test_scopes_key_step_and_selected_bones(addon, empty_blend, clip_path):
    """Which frames and bones get keys, with the default method (the model, which sees every mapped bone)."""
    bpy = empty_blend
    scene = bpy.context.scene
    armature = import_clip(bpy, clip_path)
    block(armature, EVERY_TENTH)
    channel = (quaternion_path("Hips"), 0)

    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = 15, 35
    before = snapshot(armature)
    run_operator(bpy, "fill_gaps", method="MODEL", scope="PREVIEW", key_step=1)
    assert new_key_frames(before, snapshot(armature), channel) == [15, 16, 17, 18, 19, 20] + list(range(22, 31)) + [
        32,
        33,
        34,
        35,
    ]

    select_keys(armature, (61, 81))
    before = snapshot(armature)
    run_operator(bpy, "fill_gaps", method="MODEL", scope="SELECTED", key_step=4)
    after = snapshot(armature)
    assert new_key_frames(before, after, channel) == [65, 69, 75, 79]
    new_rows = ~np.isin(after[channel]["co"][:, 0], before[channel]["co"][:, 0])
    assert set(after[channel]["type"][new_rows, 0]) == {2}  # BREAKDOWN keys, told apart from the animator's

    for pose_bone in armature.pose.bones:
        select_bone(pose_bone, pose_bone.name == "Head")
    before = snapshot(armature)
    run_operator(bpy, "fill_gaps", scope="ALL", key_step=1, selected_bones_only=True)
    after = snapshot(armature)
    assert list(after[(quaternion_path("Head"), 0)]["co"][:, 0]) == list(range(1, 102))
    assert new_key_frames(before, after, channel) == []


def select_keys(armature, frames):
    for fcurve in fcurves_of(armature):
        for point in fcurve.keyframe_points:
            point.select_control_point = point.co[0] in frames


def select_bone(pose_bone, selected):
    if "select" in pose_bone.bl_rna.properties:  # Blender 5.0
        pose_bone.select = selected
    else:
        pose_bone.bone.select = selected


def test_any_rotation_mode_and_quaternion_signs(addon, empty_blend):
    """Interpolation on a two-bone armature keyed by hand: axis-angle keys in, axis-angle keys out, SLERP
    halfway; quaternion keys on opposite hemispheres get new keys that continue the sign of the key before."""
    bpy = empty_blend
    bpy.ops.object.armature_add()
    armature = bpy.context.object
    bpy.ops.object.mode_set(mode="EDIT")
    child = armature.data.edit_bones.new("Child")
    child.head, child.tail, child.parent = (0, 0, 1), (0, 0, 2), armature.data.edit_bones["Bone"]
    bpy.ops.object.mode_set(mode="POSE")
    root, arm = armature.pose.bones["Bone"], armature.pose.bones["Child"]
    root.rotation_mode, arm.rotation_mode = "QUATERNION", "AXIS_ANGLE"
    half_turn = np.sqrt(0.5)
    for frame, quaternion, angle in ((1, (1, 0, 0, 0), 0.0), (11, (-half_turn, 0, 0, -half_turn), 2.0)):
        root.rotation_quaternion = quaternion
        arm.rotation_axis_angle = (angle, 1.0, 0.0, 0.0)
        root.keyframe_insert("rotation_quaternion", frame=frame)
        arm.keyframe_insert("rotation_axis_angle", frame=frame)
    bpy.ops.object.mode_set(mode="OBJECT")
    assert run_operator(bpy, "fill_gaps", method="INTERPOLATION") == {"FINISHED"}

    fcurves = fcurves_of(armature)
    axis_angle = [fcurves.find('pose.bones["Child"].rotation_axis_angle', index=i).evaluate(6) for i in range(4)]
    np.testing.assert_allclose(axis_angle, [1.0, 1.0, 0.0, 0.0], atol=1e-6)
    w = np.array([fcurves.find('pose.bones["Bone"].rotation_quaternion', index=0).evaluate(f) for f in range(1, 12)])
    assert np.all(w[:-1] > 0)  # new keys stay on the first key's hemisphere: 90 degrees, not 270
    np.testing.assert_allclose(w[5], np.cos(np.pi / 8), atol=1e-6)


def test_a_rig_the_model_does_not_know_asks_for_the_bone_map_or_interpolation(addon, empty_blend, shipped_model):
    """The method choice on a one-bone armature: the model refuses it, changing nothing, and says what
    to do; Spline Interpolation fills it, and continues the motion of the last keys, slowing."""
    bpy = empty_blend
    bpy.ops.object.armature_add()
    armature = bpy.context.object
    bone = armature.pose.bones["Bone"]
    for frame, angle in ((1, 0.0), (11, 1.0)):
        bone.rotation_quaternion = (np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0)
        bone.keyframe_insert("rotation_quaternion", frame=frame)
    before = snapshot(armature)
    with pytest.raises(RuntimeError, match=r"No bone of 'Armature' maps .* or choose Spline Interpolation"):
        run_operator(bpy, "fill_gaps", method="MODEL")
    with pytest.raises(RuntimeError, match=r"Bone Map .*, or choose Spline Interpolation"):
        run_operator(bpy, "predict_continuation", method="MODEL")
    assert_same_keys(before, snapshot(armature))
    assert run_operator(bpy, "fill_gaps", method="INTERPOLATION") == {"FINISHED"}
    assert run_operator(bpy, "predict_continuation", method="INTERPOLATION", prediction_frames=5) == {"FINISHED"}
    w = fcurves_of(armature).find(quaternion_path("Bone"), index=0)
    assert [point.co[0] for point in w.keyframe_points] == list(range(1, 17))
    # with no key beyond the two, the spline is the SLERP: halfway, half the angle
    np.testing.assert_allclose(w.evaluate(6), np.cos(0.25), atol=1e-6)
    # the continuation turns on the way the keys turn, each frame by less (it holds no pose, nor runs on)
    angles = 2.0 * np.arccos(np.clip([w.evaluate(frame) for frame in range(11, 17)], -1.0, 1.0))
    steps = np.diff(angles)
    assert np.all(steps > 0.0) and np.all(np.diff(steps) < 0.0)
    assert steps[0] < 0.1 and angles[-1] < 1.0 + 5 * 0.1


class _ModelStandIn:
    """Just enough of a model for the engine's window and skeleton checks (the engine's MotionModel)."""

    def __init__(self, skeleton_, window_length):
        self.skeleton, self.window_length = skeleton_, window_length

    def complete(self, root_positions, local_quaternions, known):
        return root_positions, local_quaternions


def assert_refused(bpy, armature, match, **fill_options):
    from blender_addon import fill

    before = snapshot(armature) if armature is not None else None
    with pytest.raises(fill.MotionMAEError, match=match):
        fill.fill_gaps(armature, bpy.context.scene, **fill_options)
    if before is not None:
        assert_same_keys(before, snapshot(armature))


@pytest.mark.real_data
def test_bad_input_is_refused_and_changes_nothing(addon, empty_blend, clip_path):
    """Refusals that do not depend on the method (``fill.fill_gaps`` interpolates unless given a model; the
    operator runs the default, the model), and a model's own ones, through stand-ins for the model."""
    from blender_addon import fill

    bpy = empty_blend
    with pytest.raises(RuntimeError, match="Select an armature"):
        run_operator(bpy, "fill_gaps")
    assert_refused(bpy, None, "Select an armature")

    armature = import_clip(bpy, clip_path)
    block(armature, [1, 2, 31])
    model_skeleton = fill.read_armature_motion(armature, bpy.context.scene).motion.skeleton
    short_window = _ModelStandIn(model_skeleton, 20)
    assert_refused(bpy, armature, "does not fit the model's window of 20 frames", method=short_window)
    # a model of a creature whose joints this armature has none of ('pelvis' would find the hips)
    other = _ModelStandIn(skeleton.Skeleton(("Tail", "TailTip"), np.array([-1, 0]), np.zeros((2, 3))), 64)
    assert_refused(bpy, armature, "No bone of .* maps to the model's root joint 'Tail'", method=other)
    assert_refused(bpy, armature, "no preview range", scope="PREVIEW")
    select_keys(armature, (31,))
    assert_refused(bpy, armature, "Select keys on at least two frames", scope="SELECTED")
    before = snapshot(armature)
    with pytest.raises(RuntimeError, match="Select keys on at least two frames"):
        run_operator(bpy, "fill_gaps", scope="SELECTED")  # the operator reports the same and cancels
    assert_same_keys(before, snapshot(armature))

    block(armature, [1, 2])
    assert_refused(bpy, armature, "No gaps to fill")
    block(armature, [1])
    assert_refused(bpy, armature, "keys on 1 frame")
    armature.animation_data.action = None
    assert_refused(bpy, armature, "has no action")


def test_registers_panel_menus_and_settings(addon, empty_blend):
    bpy = empty_blend
    assert bpy.types.VIEW3D_PT_motionmae.bl_category == "MotionMAE"
    assert bpy.types.VIEW3D_PT_motionmae.bl_region_type == "UI"
    for menu in ("DOPESHEET_MT_key", "GRAPH_MT_key"):
        assert addon.ui.draw_key_menu_entry in getattr(bpy.types, menu).draw._draw_funcs
    settings = bpy.context.scene.motionmae
    assert (settings.method, settings.scope, settings.selected_bones_only, settings.key_step) == (
        "MODEL",
        "ALL",
        False,
        1,
    )
    methods = settings.bl_rna.properties["method"].enum_items
    assert [(item.identifier, item.name) for item in methods] == [
        ("MODEL", "MotionMAE Model"),
        ("INTERPOLATION", "Spline Interpolation"),
    ]
    for operator in (addon.operators.MOTIONMAE_OT_fill_gaps, addon.operators.MOTIONMAE_OT_predict_continuation):
        assert operator.bl_options == {"REGISTER", "UNDO"}  # the whole fill is one undo step


def test_model_choice(addon, tmp_path):
    from blender_addon import core, fill

    if core.runtime.shipped_model_path() is None:
        assert fill.resolve_method("") == "spline" and fill.method_name("") == "spline interpolation"
    else:
        assert fill.resolve_method("").window_length > 0
        assert fill.method_name("") == core.runtime.shipped_model_path().name
    assert fill.resolve_method("", use_model=False) == "spline"
    # choosing interpolation needs no model file, not even the one in the preferences
    assert fill.resolve_method(str(tmp_path / "missing.npz"), use_model=False) == "spline"
    with pytest.raises(fill.MotionMAEError, match="does not exist"):
        fill.resolve_method(str(tmp_path / "missing.npz"))
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes(b"not weights")
    with pytest.raises(fill.MotionMAEError, match="cannot run model files|could not be loaded"):
        fill.resolve_method(str(damaged))


def write_long_take(bandai_dir, path, num_frames):
    """Test-split walks of one skeleton, one after another, as one BVH take of ``num_frames`` frames."""
    header, frame_time, frames = None, None, []
    for clip in sorted(bandai_dir.glob("dataset-2_walk_normal_0[0-9][05].bvh")):
        lines = clip.read_text().splitlines()
        time_line = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
        header, frame_time = header or lines[: time_line - 1], frame_time or lines[time_line]
        frames += lines[time_line + 1 :]
        if len(frames) >= num_frames:
            break
    path.write_text("\n".join([*header, f"Frames: {num_frames}", frame_time, *frames[:num_frames]]) + "\n")


@pytest.mark.real_data
@pytest.mark.slow
def test_fill_every_gap_of_a_thousand_frame_action(addon, empty_blend, bandai_dir, tmp_path):
    """Every gap of a 1,000-frame action, keys on every 10th frame, with the default method (the shipped
    model): a key on every frame afterwards. How long it takes is the SPEED benchmark's to say
    (`motionmae bench-speed`), not a test's."""
    take = tmp_path / "take.bvh"
    write_long_take(bandai_dir, take, 1000)
    armature = import_clip(empty_blend, take)
    block(armature, [*range(1, 1001, 10), 1000])
    assert run_operator(empty_blend, "fill_gaps", method="MODEL") == {"FINISHED"}
    assert len(fcurves_of(armature).find(quaternion_path("Hips"), index=0).keyframe_points) == 1000


def test_partly_keyed_rotation_gets_keys_on_every_channel(addon, empty_blend):
    """Interpolation with keys on one Euler channel only: the new keys carry the whole rotation, in the
    bone's group."""
    bpy = empty_blend
    bpy.ops.object.armature_add()
    armature = bpy.context.object
    bone = armature.pose.bones["Bone"]
    bone.rotation_mode = "XYZ"
    for frame, angle in ((1, 0.0), (11, 1.0)):
        bone.rotation_euler = (angle, 0.0, 0.0)
        bone.keyframe_insert("rotation_euler", index=0, frame=frame)
    assert run_operator(bpy, "fill_gaps", method="INTERPOLATION") == {"FINISHED"}
    fcurves = fcurves_of(armature)
    curves = [fcurves.find('pose.bones["Bone"].rotation_euler', index=i) for i in range(3)]
    assert [len(curve.keyframe_points) for curve in curves] == [11, 9, 9]
    np.testing.assert_allclose([curve.evaluate(6) for curve in curves], [0.5, 0.0, 0.0], atol=1e-6)
    assert curves[1].group is not None and curves[1].group.name == "Bone"


@pytest.mark.real_data
def test_the_report_says_when_the_fill_kept_the_takes_curves(addon, empty_blend, clip_path):
    """A model of another body (the clip's skeleton with legs a third longer) and five keys, two of them to
    hold out: too few to trust that model on this rig, so Fill Gaps leaves the take's own curves and keys as
    they are, and the report says so."""
    from blender_addon import fill
    from tests.motion.test_engine import ShiftingModel

    own = bvh.read_bvh(clip_path).skeleton
    legs = np.array([1.3 if "Leg" in name or "Foot" in name else 1.0 for name in own.names])[:, None]
    model = ShiftingModel(skeleton.Skeleton(own.names, own.parents, legs * own.offsets), step=(0.0, 0.05, 0.0))
    armature = import_clip(empty_blend, clip_path)
    block(armature, [1, 11, 21, 31, 41])
    before = snapshot(armature)
    report = fill.fill_gaps(armature, empty_blend.context.scene, method=model)
    assert report.kept_curves and "Kept your curves in 4 gaps, nothing keyed" in report.message()
    after = snapshot(armature)
    assert after.keys() == before.keys()
    for curve, state in before.items():
        for attribute, values in state.items():
            np.testing.assert_array_equal(after[curve][attribute], values)


@pytest.mark.real_data
def test_a_bone_above_the_hips_that_carries_the_travel_is_keyed_with_the_fill(addon, empty_blend, data_cache):
    """An iClone / CC3 export (rigs-dev): RL_BoneRoot above the hips carries the run's travel, the hips bone
    has no location keys. Fill Gaps with the model keys RL_BoneRoot's location in the gaps, so that the hips go
    where the engine's fill puts them, and gives the hips bone no location keys (before, the root's fill was
    not written at all: the travel stayed on Blender's curves, 1.8x the error of the add-on's spline at keys
    every 5 frames on the rig benchmark)."""
    from blender_addon import fill

    path = data_cache / "rigs-dev" / "other" / "cc3_iclone_cmu002_03_runjog.bvh"
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    bpy = empty_blend
    armature = import_clip(bpy, path)
    keyed_frames = np.arange(1, 62, 10)
    block(armature, keyed_frames)
    scene, method = bpy.context.scene, fill.resolve_method("")
    data = fill.read_armature_motion(armature, scene, method)
    assert data.take.mapping.rig.names[data.take.travel_bone] == "RL_BoneRoot"
    expected = engine.fill_motion(data.motion, data.known, method, data.curves)
    travel = ('pose.bones["RL_BoneRoot"].location', 0)
    before = snapshot(armature)
    assert ('pose.bones["CC_Base_Hip"].location', 0) not in before
    assert run_operator(bpy, "fill_gaps", method="MODEL", scope="ALL") == {"FINISHED"}
    after = snapshot(armature)
    assert_original_keys_kept(before, after)
    assert after.keys() == before.keys()  # no location keys on the hips bone
    assert new_key_frames(before, after, travel) == sorted(set(range(1, 62)) - set(keyed_frames))
    filled = fill.read_armature_motion(armature, scene, method)
    unknown = ~data.known[:, 0]
    np.testing.assert_allclose(filled.motion.root_positions[unknown], expected.root_positions[unknown], atol=1e-3)
    assert np.abs(expected.root_positions - data.curves.motion.root_positions)[unknown].max() > 0.5
