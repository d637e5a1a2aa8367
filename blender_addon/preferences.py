"""Add-on preferences: which model fills the gaps."""

import bpy


class MotionMAEPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    model_path: bpy.props.StringProperty(
        name="Model File",
        description="Exported MotionMAE weights; empty uses the shipped model, or spline interpolation without one",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "model_path")


def model_path(context) -> str:
    """The model file chosen in the preferences; empty where the add-on was registered without them."""
    addon = context.preferences.addons.get(__package__)
    return bpy.path.abspath(addon.preferences.model_path) if addon and addon.preferences else ""
