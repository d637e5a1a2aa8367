"""The add-on never changes what the animator keyed, and says why when it refuses or leaves things alone.

In real Blender, through the operators (their report is printed as
``Info: ...`` or ``Warning: ...``; a refusal raises with ``Error: ...``), on
hand-built one-bone armatures filled with Interpolation, and on the Bandai-Namco-2
test clip with the shipped model.
"""

import numpy as np
import pytest

from tests.addon.test_addon_fill import (
    CLIP,
    EVERY_TENTH,
    assert_original_keys_kept,
    assert_same_keys,
    block,
    fcurves_of,
    import_clip,
    new_key_frames,
    run_operator,
    snapshot,
)

pytestmark = pytest.mark.blender

PROPERTIES = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle")


@pytest.fixture(scope="module")
def addon(bpy_module):
    import blender_addon

    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


def one_bone_armature(bpy, rotation_mode="XYZ"):
    bpy.ops.object.armature_add()
    armature = bpy.context.object
    armature.pose.bones["Bone"].rotation_mode = rotation_mode
    return armature


def key(pose_bone, property_name, frame, value, components):
    """Poses ``property_name`` at ``value`` and keys only ``components`` of it, as an animator may."""
    setattr(pose_bone, property_name, value)
    for component in components:
        pose_bone.keyframe_insert(property_name, index=component, frame=frame)


def posed_values(armature, frames, bones=None):
    """What Blender poses on ``frames``, per (bone, property): every component, from its F-curve where
    it has keys, else the bone's current value."""
    fcurves = fcurves_of(armature)
    result = {}
    for pose_bone in armature.pose.bones if bones is None else [armature.pose.bones[b] for b in bones]:
        for property_name in PROPERTIES:
            current = getattr(pose_bone, property_name)
            columns = []
            for component in range(len(current)):
                fcurve = fcurves.find(pose_bone.path_from_id(property_name), index=component)
                if fcurve is None or not len(fcurve.keyframe_points):
                    columns.append(np.full(len(frames), current[component]))
                else:
                    columns.append([fcurve.evaluate(float(frame)) for frame in frames])
            result[pose_bone.name, property_name] = np.stack(columns, axis=-1)
    return result


def assert_same_pose(before, after):
    for channel, values in before.items():
        np.testing.assert_array_equal(after[channel], values, err_msg=str(channel))


def run_and_report(bpy, capfd, name, **settings):
    """Runs the operator; returns its report, the line it printed."""
    capfd.readouterr()
    assert run_operator(bpy, name, **settings) == {"FINISHED"}
    printed = capfd.readouterr()
    lines = [line for line in (printed.out + printed.err).splitlines() if line.startswith(("Info:", "Warning:"))]
    assert len(lines) == 1, lines
    return lines[0]


def refusal(bpy, name, **settings):
    with pytest.raises(RuntimeError) as error:
        run_operator(bpy, name, **settings)
    return str(error.value)


PARTLY_KEYED = {
    # rotation mode, property, its value on frames 1 and 11 as a function of a, the components keyed
    "euler_x_and_z": ("XYZ", "rotation_euler", lambda a: (a, 0.4, 0.5 * a), (0, 2)),
    "quaternion_w_and_x": ("QUATERNION", "rotation_quaternion", lambda a: (np.cos(a), np.sin(a), 0.3, 0.2), (0, 1)),
    "axis_angle_angle_and_x": ("AXIS_ANGLE", "rotation_axis_angle", lambda a: (a, 1.0, 0.6, 0.8), (0, 1)),
    "location_x": ("XYZ", "location", lambda a: (a, 0.5, -0.2), (0,)),
}


@pytest.mark.parametrize("operator", ["fill_gaps", "predict_continuation"])
@pytest.mark.parametrize("case", PARTLY_KEYED)
def test_partly_keyed_bones_keep_their_pose_on_every_key_frame(addon, empty_blend, capfd, case, operator):
    """Keys on some components only (the others posed, not keyed), and on frame 4 only on the other
    property: every component of the bone evaluates on frames 1, 4 and 11 exactly as before."""
    bpy = empty_blend
    mode, property_name, pose, components = PARTLY_KEYED[case]
    armature = one_bone_armature(bpy, mode)
    bone = armature.pose.bones["Bone"]
    other = "location" if property_name != "location" else "rotation_euler"
    for frame, a in ((1, 0.0), (11, 1.0)):
        key(bone, property_name, frame, pose(a), components)
    for frame, value in ((1, 0.0), (4, 0.25), (11, 0.5)):
        key(bone, other, frame, (value, 0.0, 0.0), (0,))
    setattr(bone, property_name, pose(0.3))  # the unkeyed components' pose, which Blender keeps
    key_frames = [1, 4, 11]
    before_pose, before = posed_values(armature, key_frames), snapshot(armature)

    report = run_and_report(bpy, capfd, operator, method="INTERPOLATION", prediction_frames=5)
    assert report.startswith("Info: Filled 2 gaps" if operator == "fill_gaps" else "Info: Predicted 5 frames")
    after = snapshot(armature)
    assert_original_keys_kept(before, after)
    assert_same_pose(before_pose, posed_values(armature, key_frames))
    written = [2, 3] + list(range(5, 11)) if operator == "fill_gaps" else list(range(12, 17))
    for component in range(len(pose(0.0))):
        channel = (bone.path_from_id(property_name), component)
        new_frames = key_frames_of(after, channel) - key_frames_of(before, channel)
        # the new keys, and keys of the old values on key frames where they would have moved the pose
        assert set(written) <= new_frames <= set(written) | set(key_frames)


def key_frames_of(keys_snapshot, channel):
    return set(keys_snapshot[channel]["co"][:, 0]) if channel in keys_snapshot else set()


@pytest.fixture
def clip_path_or_skip(bandai_dir):
    path = bandai_dir / CLIP
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return path


@pytest.mark.real_data
def test_model_fill_keeps_the_pose_of_bones_keyed_on_one_euler_component(addon, empty_blend, clip_path_or_skip):
    """The shipped model on the clip in its ZXY Euler mode, blocked on every tenth frame, with some bones
    keyed on Z only: their X and Y curves are created, and the pose on every key frame stays exact."""
    from blender_addon import fill

    bpy = empty_blend
    if isinstance(fill.resolve_method(""), str):
        pytest.skip("this checkout ships no weights")
    armature = import_clip(bpy, clip_path_or_skip, rotate_mode="NATIVE")
    block(armature, EVERY_TENTH)
    fcurves = fcurves_of(armature)
    partly_keyed = ("Spine", "UpperArm_L", "UpperLeg_R")
    for name in partly_keyed:
        bone = armature.pose.bones[name]
        for component in (0, 1):
            fcurves.remove(fcurves.find(bone.path_from_id("rotation_euler"), index=component))
        bone.rotation_euler = (0.2, -0.3, bone.rotation_euler[2])
    before_pose, before = posed_values(armature, EVERY_TENTH), snapshot(armature)
    assert run_operator(bpy, "fill_gaps", method="MODEL") == {"FINISHED"}
    after = snapshot(armature)
    assert_original_keys_kept(before, after)
    assert_same_pose(before_pose, posed_values(armature, EVERY_TENTH))
    x_curve = (armature.pose.bones["Spine"].path_from_id("rotation_euler"), 0)
    assert set(range(2, 101)) - set(EVERY_TENTH) <= set(after[x_curve]["co"][:, 0])


def test_locked_curves_are_left_alone_and_reported(addon, empty_blend, capfd):
    """A locked rotation curve keeps its whole rotation as it was (its components make one rotation); a
    locked location axis keeps only itself."""
    bpy = empty_blend
    armature = one_bone_armature(bpy)
    bone = armature.pose.bones["Bone"]
    for frame, a in ((1, 0.0), (11, 1.0)):
        key(bone, "rotation_euler", frame, (a, 0.0, 0.2), (0, 1, 2))
        key(bone, "location", frame, (a, 2 * a, 0.0), (0, 1, 2))
    fcurves = fcurves_of(armature)
    fcurves.find(bone.path_from_id("rotation_euler"), index=2).lock = True
    fcurves.find(bone.path_from_id("location"), index=0).lock = True
    before = snapshot(armature)

    report = run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION")
    assert report.startswith("Warning: Filled 1 gaps")
    assert report.endswith(
        "skipped 2 locked curves (Bone rotation_euler[2], Bone location[0]) and the 2 unlocked curves of the "
        "same rotations"
    )
    after = snapshot(armature)
    untouched = [(bone.path_from_id("rotation_euler"), i) for i in range(3)] + [(bone.path_from_id("location"), 0)]
    assert_same_keys({c: before[c] for c in untouched}, {c: after[c] for c in untouched})
    for component in (1, 2):
        assert new_key_frames(before, after, (bone.path_from_id("location"), component)) == list(range(2, 11))


def test_a_linked_action_is_refused_and_stays_as_it_was(addon, empty_blend, tmp_path):
    bpy = empty_blend
    armature = one_bone_armature(bpy)
    bone = armature.pose.bones["Bone"]
    for frame, a in ((1, 0.0), (11, 1.0)):
        key(bone, "rotation_euler", frame, (a, 0.0, 0.0), (0, 1, 2))
    armature.animation_data.action.name = "Walk"
    library = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library), copy=True)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    armature = one_bone_armature(bpy)
    with bpy.data.libraries.load(str(library), link=True) as (_, linked):
        linked.actions = ["Walk"]
    action = linked.actions[0]
    assert action.library is not None
    armature.animation_data_create().action = action
    if hasattr(armature.animation_data, "action_slot"):  # Blender 4.4+: the slot the action was keyed in
        armature.animation_data.action_slot = action.slots[0]
    before = snapshot(armature)
    assert len(before) == 3
    message = refusal(bpy, "fill_gaps", method="INTERPOLATION")
    assert "Action 'Walk' is linked from" in message and "library.blend" in message and "Make Local" in message
    assert "is linked" in refusal(bpy, "predict_continuation", method="INTERPOLATION")
    assert_same_keys(before, snapshot(armature))


def keyed_rotation(bpy):
    armature = one_bone_armature(bpy)
    bone = armature.pose.bones["Bone"]
    for frame, a in ((1, 0.0), (11, 1.0)):
        key(bone, "rotation_euler", frame, (a, 0.0, 0.0), (0, 1, 2))
    return armature


def test_a_shared_action_is_filled_with_a_warning(addon, empty_blend, capfd):
    """A fake user is no user; a second armature on the same action (and slot) is, and changes too."""
    bpy = empty_blend
    armature = keyed_rotation(bpy)
    action = armature.animation_data.action
    action.use_fake_user = True
    assert run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION").startswith("Info: Filled 1 gaps")

    block(armature, [1, 11])
    other = one_bone_armature(bpy)
    other.name = "Stunt double"
    other.animation_data_create().action = action
    if hasattr(other.animation_data, "action_slot"):  # Blender 4.4+: sharing the F-curves means sharing a slot
        other.animation_data.action_slot = armature.animation_data.action_slot
    bpy.context.view_layer.objects.active = armature
    report = run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION")
    assert report.startswith("Warning: Filled 1 gaps")
    assert f"action '{action.name}' also animates 'Stunt double', which changed too" in report


def test_an_action_in_an_nla_strip_is_filled_in_tweak_mode(addon, empty_blend, capfd):
    """Outside tweak mode the operator says how to get there; in it, it fills the tweaked strip's action
    (in the action's own frames, whatever the strip's offset)."""
    bpy = empty_blend
    armature = keyed_rotation(bpy)
    animation = armature.animation_data
    action = animation.action
    track = animation.nla_tracks.new()
    strip = track.strips.new("Walk", 21, action)
    animation.action = None
    before = snapshot_of_action(armature, action)
    for operator in ("fill_gaps", "predict_continuation"):
        message = refusal(bpy, operator, method="INTERPOLATION")
        assert "only NLA strips" in message and "press Tab to tweak" in message
    assert_same_keys(before, snapshot_of_action(armature, action))

    strip.select = True
    animation.nla_tracks.active = track
    animation.use_tweak_mode = True
    assert animation.action == action
    assert run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION").startswith("Info: Filled 1 gaps")
    after = snapshot(armature)
    assert_original_keys_kept(before, after)
    assert new_key_frames(before, after, ('pose.bones["Bone"].rotation_euler', 0)) == list(range(2, 11))
    animation.use_tweak_mode = False


def snapshot_of_action(armature, action):
    """The snapshot of ``action``'s keys for ``armature``, while it is only in a strip."""
    animation = armature.animation_data
    animation.action = action
    if hasattr(animation, "action_slot"):
        animation.action_slot = action.slots[0]
    try:
        return snapshot(armature)
    finally:
        animation.action = None


def test_new_keys_under_a_noise_modifier_are_the_fill_of_the_keys(addon, empty_blend, capfd):
    """The modifier stays on the curve and applies to the new keys too: the keys are the fill of the keys'
    values (a rotation 0 -> 1 about X: 0.1 per frame), and the curve evaluates to that plus the noise."""
    bpy = empty_blend
    armature = keyed_rotation(bpy)
    x_curve = fcurves_of(armature).find('pose.bones["Bone"].rotation_euler', index=0)
    noise = x_curve.modifiers.new("NOISE")
    noise.strength, noise.scale = 0.5, 2.0
    frames = np.arange(1, 12)
    noisy = np.array([x_curve.evaluate(float(frame)) for frame in frames])
    noise.mute = True
    offsets = noisy - np.array([x_curve.evaluate(float(frame)) for frame in frames])
    noise.mute = False
    assert np.abs(offsets).max() > 0.05  # the noise is there to be doubled

    assert run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION").startswith("Info: Filled 1 gaps")
    points = x_curve.keyframe_points
    np.testing.assert_allclose([point.co[1] for point in points], (frames - 1) / 10, atol=1e-6)
    np.testing.assert_allclose([x_curve.evaluate(float(f)) for f in frames], (frames - 1) / 10 + offsets, atol=1e-6)
    assert list(x_curve.modifiers) == [noise] and not noise.mute


def test_a_locked_group_locks_its_curves(addon, empty_blend, capfd):
    """Locking the bone's channel group locks its curves, as Blender's own keying has it."""
    bpy = empty_blend
    armature = one_bone_armature(bpy)
    bone = armature.pose.bones["Bone"]
    for frame, a in ((1, 0.0), (11, 1.0)):
        bone.rotation_euler = (a, 0.0, 0.0)
        bone.keyframe_insert("rotation_euler", frame=frame, group="Bone")  # 4.2 groups only when asked
    group = fcurves_of(armature).find('pose.bones["Bone"].rotation_euler', index=0).group
    assert group.name == "Bone"
    group.lock = True
    before = snapshot(armature)
    report = run_and_report(bpy, capfd, "fill_gaps", method="INTERPOLATION")
    assert report.startswith("Warning: Filled 1 gaps")
    assert report.endswith(
        "skipped 3 locked curves (Bone rotation_euler[0], Bone rotation_euler[1], Bone rotation_euler[2])"
    )
    assert_same_keys(before, snapshot(armature))
