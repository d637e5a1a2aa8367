"""The operators. Each is one undo step; a refused request reports why and changes nothing."""

from contextlib import contextmanager

import bpy

from . import bone_map, fill, keys, preferences


class _ArmatureOperator:
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            cls.poll_message_set("Select an armature")
            return False
        return True


class _MotionMAEOperator(_ArmatureOperator):
    def execute(self, context):
        settings = context.scene.motionmae
        try:
            method = fill.resolve_method(preferences.model_path(context), use_model=settings.method == "MODEL")
            with keys.write_log() as log, _progress_cursor(context.window_manager) as progress:
                style = keys.KeyStyle.from_preferences(context.preferences)
                report = self.run(context, settings, method, style, progress)
        except fill.MotionMAEError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        warnings = [*_locked_warnings(log), *_shared_action_warnings(context.active_object)]
        self.report({"WARNING"} if warnings else {"INFO"}, "; ".join([report.message(), *warnings]))
        return {"FINISHED"}


@contextmanager
def _progress_cursor(window_manager):
    """Blender's progress cursor from 0 to 1 while the model fills (ended however the fill ends)."""
    window_manager.progress_begin(0.0, 1.0)
    try:
        yield window_manager.progress_update
    finally:
        window_manager.progress_end()


def _plural(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _locked_warnings(log: keys.WriteLog) -> list[str]:
    if not log.locked:
        return []
    names = ", ".join(log.locked[:3]) + (", ..." if len(log.locked) > 3 else "")
    warning = f"skipped {_plural(len(log.locked), 'locked curve')} ({names})"
    if log.unlocked_with_locked:
        warning += f" and the {_plural(log.unlocked_with_locked, 'unlocked curve')} of the same rotations"
    return [warning]


def _shared_action_warnings(armature) -> list[str]:
    """The keys went into F-curves that animate other data-blocks too: they changed as well."""
    others = keys.other_users(armature)
    if not others:
        return []
    action = armature.animation_data.action
    names = ", ".join(f"'{name}'" for name in others)
    return [f"action '{action.name}' also animates {names}, which changed too (Make Single User to keep it apart)"]


class MOTIONMAE_OT_fill_gaps(_MotionMAEOperator, bpy.types.Operator):
    """Fill the gaps between keys of the active armature's action with in-between poses"""

    bl_idname = "motionmae.fill_gaps"
    bl_label = "Fill Gaps"

    def run(self, context, settings, method, style, progress):
        return fill.fill_gaps(
            context.active_object,
            context.scene,
            scope=settings.scope,
            selected_bones_only=settings.selected_bones_only,
            key_step=settings.key_step,
            method=method,
            style=style,
            progress=progress,
        )


class MOTIONMAE_OT_predict_continuation(_MotionMAEOperator, bpy.types.Operator):
    """Continue the active armature's motion for a number of frames after its last key"""

    bl_idname = "motionmae.predict_continuation"
    bl_label = "Predict Continuation"

    def run(self, context, settings, method, style, progress):
        return fill.predict_continuation(
            context.active_object,
            context.scene,
            num_frames=settings.prediction_frames,
            selected_bones_only=settings.selected_bones_only,
            key_step=settings.key_step,
            method=method,
            style=style,
            progress=progress,
        )


class MOTIONMAE_OT_detect_bone_map(_ArmatureOperator, bpy.types.Operator):
    """Find the bone for each of the model's joints by the bones' names, into the armature's bone map"""

    bl_idname = "motionmae.detect_bone_map"
    bl_label = "Detect Bone Map"

    def execute(self, context):
        armature = context.active_object
        try:
            names, parents = fill.model_joints(fill.resolve_method(preferences.model_path(context)))
        except fill.MotionMAEError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        found, notes = bone_map.detect_bone_map(armature, names, parents)
        message = f"Found bones for {found} of {len(names)} joints on '{armature.name}'"
        if notes:
            more = f" and {len(notes) - 3} more" if len(notes) > 3 else ""
            message += f"; left out as they hang elsewhere: {'; '.join(notes[:3])}{more}"
        self.report({"WARNING"} if notes else {"INFO"}, message)
        return {"FINISHED"}
