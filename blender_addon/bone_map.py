"""Which of an armature's bones stand for which of the model's joints, and the armature's rest pose as arrays.

With a model, each of its joints is driven by one bone: the one the
armature's bone map names (``Armature.motionmae_bone_map``, saved with the
armature and edited in the panel), else the one found by name
(:func:`motionmae_core.motion.bone_names.match_bones`). Bones that stand for no
joint (fingers, twist segments, props) are left alone.

Without a model the joints are the armature's own bones
(:func:`armature_skeleton`), rooted at the bone that carries the motion.
"""

from __future__ import annotations

import numpy as np

from . import keys
from .core import bone_names, retarget


class BoneMapError(Exception):
    """The armature's bone map names something the armature does not have."""


def armature_rig(armature) -> retarget.Rig:
    """The armature's bones at rest, parents first, with the object's world matrix."""
    ordered, stack = [], [bone for bone in reversed(armature.data.bones) if bone.parent is None]
    while stack:
        bone = stack.pop()
        ordered.append(bone)
        stack.extend(reversed(bone.children))
    index = {bone.name: i for i, bone in enumerate(ordered)}
    return retarget.Rig(
        names=[bone.name for bone in ordered],
        parents=[index[bone.parent.name] if bone.parent else -1 for bone in ordered],
        rest_matrices=np.array([np.array(bone.matrix_local) for bone in ordered]),
        tails=np.array([np.array(bone.tail_local) for bone in ordered]),
        world_matrix=np.array(armature.matrix_world),
    )


def map_joints_to_bones(skeleton, armature) -> list[str | None]:
    """Per joint, the name of the bone that drives it, or None where none does.

    The armature's bone map decides for the joints it lists (an empty bone:
    none); the others are matched by name, to bones the map does not use.
    """
    rig = armature_rig(armature)
    automatic = bone_names.match_bones(skeleton.names, skeleton.parents, rig.names, rig.parents)
    bones = [rig.names[bone] if bone is not None else None for bone in automatic]
    stored = {entry.joint: entry.bone for entry in armature.data.motionmae_bone_map}
    for joint, bone in stored.items():
        if bone and bone not in armature.data.bones:
            raise BoneMapError(
                f"The bone map of '{armature.name}' gives joint {joint} the bone '{bone}', which it does not have"
            )
    taken = {bone for joint, bone in stored.items() if bone and joint in skeleton.names}
    return [
        (stored[joint] or None) if joint in stored else (None if bone in taken else bone)
        for joint, bone in zip(skeleton.names, bones, strict=True)
    ]


def detect_bone_map(armature, joint_names, joint_parents) -> tuple[int, list[str]]:
    """Fills the armature's bone map with the bones found by name for the joints; returns how many have one
    and notes on bones named as a body part but left out, as they do not hang where that part would."""
    rig = armature_rig(armature)
    bones, notes = bone_names.match_bones_with_notes(joint_names, joint_parents, rig.names, rig.parents)
    entries = armature.data.motionmae_bone_map
    entries.clear()
    for joint, bone in zip(joint_names, bones, strict=True):
        entry = entries.add()
        entry.joint = joint
        entry.bone = rig.names[bone] if bone is not None else ""
    return sum(bone is not None for bone in bones), notes


def _is_static_at_rest(pose_bone, fcurves) -> bool:
    """True when no key moves the bone from its rest pose and it is not posed away from it now."""
    for fcurve in keys.bone_fcurves(fcurves, pose_bone):
        rest = keys.REST_VALUES.get(fcurve.data_path.rpartition(".")[2])
        if rest is None:
            continue
        coordinates = np.empty(2 * len(fcurve.keyframe_points))
        fcurve.keyframe_points.foreach_get("co", coordinates)
        if not np.allclose(coordinates[1::2], rest[fcurve.array_index], atol=1e-6):
            return False
    return np.allclose(np.array(pose_bone.matrix_basis), np.eye(4), atol=1e-6)


def _root_bone(armature, fcurves):
    """The top of the largest bone tree, below any static dummy roots with a single child
    (such as Bandai-Namco's ``joint_Root``), which :func:`motionmae_core.motion.bvh.read_bvh` folds away too."""
    tops = [bone for bone in armature.data.bones if bone.parent is None]
    root = max(tops, key=lambda bone: len(bone.children_recursive))
    while len(root.children) == 1 and _is_static_at_rest(armature.pose.bones[root.name], fcurves):
        root = root.children[0]
    return root


def armature_skeleton(armature, fcurves):
    """The armature's own bones below its root as a skeleton in the model's axes (world units)."""
    root = _root_bone(armature, fcurves)
    bones, parents, stack = [], [], [(root, -1)]
    while stack:
        bone, parent = stack.pop()
        parents.append(parent)
        bones.append(bone)
        stack.extend((child, len(bones) - 1) for child in reversed(bone.children))
    world = np.array(armature.matrix_world)
    heads = np.array([np.array(bone.head_local) for bone in bones]) @ world[:3, :3].T + world[:3, 3]
    return retarget.skeleton_from_rest_heads([bone.name for bone in bones], parents, heads)
