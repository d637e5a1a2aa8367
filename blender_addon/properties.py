"""The Fill Gaps / Predict Continuation options, kept on the scene so they are saved with the file."""

import bpy


class MotionMAESettings(bpy.types.PropertyGroup):
    method: bpy.props.EnumProperty(
        name="Method",
        description="What makes the new poses",
        items=(
            (
                "MODEL",
                "MotionMAE Model",
                "The model file chosen in the add-on's preferences, else the shipped model; "
                "the rig's bones must map to the model's joints (see the Bone Map)",
            ),
            (
                "INTERPOLATION",
                "Spline Interpolation",
                "A cubic through each bone's keys (its rotation, and the root's location), running on through "
                "a key as the motion does, where keys are close as smooth as they allow; works on any rig, no "
                "bone map needed; Predict Continuation carries "
                "the last keys' motion on, slowing to a stop",
            ),
        ),
        default="MODEL",
    )
    scope: bpy.props.EnumProperty(
        name="Gaps",
        description="Which gaps between keys Fill Gaps fills",
        items=(
            ("ALL", "All", "Every gap between keys of the action"),
            ("PREVIEW", "Preview Range", "Only gaps inside the scene's preview range"),
            ("SELECTED", "Selected Keys", "Only gaps between the first and last selected key"),
        ),
        default="ALL",
    )
    selected_bones_only: bpy.props.BoolProperty(
        name="Selected Bones Only",
        description="Write keys only on selected bones (all mapped bones still guide the motion)",
        default=False,
    )
    key_step: bpy.props.IntProperty(
        name="Key Every",
        description="Key every frame (1), or only every n-th frame after a key, as breakdowns",
        default=1,
        min=1,
        soft_max=10,
    )
    prediction_frames: bpy.props.IntProperty(
        name="Frames",
        description="How many frames Predict Continuation adds after the last key",
        default=30,
        min=1,
        soft_max=240,
    )


class MotionMAEBoneMapEntry(bpy.types.PropertyGroup):
    """One line of an armature's bone map: the model joint and the bone that drives it."""

    joint: bpy.props.StringProperty(name="Joint", description="A joint of the model's skeleton")
    bone: bpy.props.StringProperty(
        name="Bone", description="The bone that drives the joint; empty: none (the joint holds its rest pose)"
    )
