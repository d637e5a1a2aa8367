"""Reading an armature's keys from its F-curves and writing new keys into them.

Blender 4.2-4.3 keep an action's F-curves in ``action.fcurves``; Blender 4.4
and later keep them per slot, in a channelbag of a keyframe strip of a layer
(``action.fcurves`` is gone in 5.0). Everything here goes through
:func:`action_fcurves`, so the rest of the add-on does not care which.

Values come from ``FCurve.evaluate`` rather than ``scene.frame_set``: it is
fast and leaves the scene alone. They are the keys' values: F-curve modifiers
(noise, cycles...) are muted while evaluating, because they stay on the curve
and apply to the new keys as much as to the old. New keys are appended with
``keyframe_points.add`` and ``foreach_set`` and then sorted by
``FCurve.update``, which never moves an existing key.

An animator's keys stay as they were: locked F-curves are never written
(what was left alone goes into the :func:`write_log`), and a component that
had no key on some of the bone's key frames gets one there with the value it
had, so new keys around it cannot change the pose the animator keyed.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy_extras import anim_utils

ROTATION_PROPERTIES = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
EULER_PROPERTY = "rotation_euler"
# the values a pose bone has in its rest pose, per transform property
REST_VALUES = {
    "location": (0.0, 0.0, 0.0),
    "rotation_quaternion": (1.0, 0.0, 0.0, 0.0),
    "rotation_euler": (0.0, 0.0, 0.0),
    "rotation_axis_angle": (0.0, 0.0, 1.0, 0.0),
    "scale": (1.0, 1.0, 1.0),
}


def _slotted_actions() -> bool:
    """Blender 4.4 introduced action slots; 5.0 removed the legacy ``Action.fcurves``."""
    return "action_slot" in bpy.types.AnimData.bl_rna.properties


def action_fcurves(obj):
    """The F-curves that animate ``obj`` (a collection with ``new``/``find``), or None without any."""
    animation = obj.animation_data
    if animation is None or animation.action is None:
        return None
    if _slotted_actions():
        channelbag = anim_utils.action_get_channelbag_for_slot(animation.action, animation.action_slot)
        return channelbag.fcurves if channelbag is not None else None
    return animation.action.fcurves


def other_users(obj) -> list[str]:
    """Names of the other data-blocks that the F-curves animating ``obj`` animate too: new keys change them.

    From 4.4 an action's F-curves are per slot, and only the users of ``obj``'s slot share them.
    """
    animation = obj.animation_data
    if animation is None or animation.action is None:
        return []
    if _slotted_actions():
        slot = animation.action_slot
        users = slot.users() if slot is not None else ()
    else:
        users = bpy.data.user_map(subset={animation.action})[animation.action]
    return sorted(user.name for user in users if user != obj)


def is_editable(action) -> bool:
    """False for an action linked from another file: Blender does not let the animator change it."""
    return action.library is None and getattr(action, "is_editable", True)


def has_nla_strips(animation) -> bool:
    return any(len(track.strips) for track in animation.nla_tracks)


def new_fcurve(fcurves, data_path: str, index: int, group: str):
    """A new F-curve in the bone's group: ``action_group`` before 4.4, ``group_name`` from 5.0, none between."""
    parameters = fcurves.bl_rna.functions["new"].parameters
    for group_parameter in ("group_name", "action_group"):
        if group_parameter in parameters:
            return fcurves.new(data_path, index=index, **{group_parameter: group})
    return fcurves.new(data_path, index=index)


def rotation_property(pose_bone) -> str:
    return ROTATION_PROPERTIES.get(pose_bone.rotation_mode, EULER_PROPERTY)


def is_selected(pose_bone) -> bool:
    """Blender 5.0 keeps pose selection on the pose bone, earlier versions on its bone."""
    if "select" in pose_bone.bl_rna.properties:
        return pose_bone.select
    return pose_bone.bone.select


@dataclass
class Channels:
    """One transform property of a pose bone: its F-curve per component (None where it has none)."""

    pose_bone: object
    property_name: str
    fcurves: list
    collection: object  # where missing components' F-curves are created

    @property
    def data_path(self) -> str:
        return self.pose_bone.path_from_id(self.property_name)

    @property
    def components_belong_together(self) -> bool:
        """A rotation's components make one rotation: none of them is written without the others."""
        return self.property_name != "location"

    @property
    def is_animated(self) -> bool:
        return any(fcurve is not None and len(fcurve.keyframe_points) for fcurve in self.fcurves)

    def keyed_frames(self, selected_only: bool = False) -> np.ndarray:
        """Frames (sorted ints) where any component has a key; a key between frames counts for the nearest."""
        return _keyed_frames([fcurve for fcurve in self.fcurves if fcurve is not None], selected_only)

    def values(self, frames: np.ndarray) -> np.ndarray:
        """The keys' values (len(frames), components) at integer frames, without F-curve modifiers;
        unanimated components hold the pose bone's current value, as Blender poses them."""
        result = np.empty((len(frames), len(self.fcurves)))
        for component in range(len(self.fcurves)):
            result[:, component] = self.component_values(component, frames)
        return result

    def component_values(self, component: int, frames: np.ndarray):
        """One column of :meth:`values`: a list per frame, or one number for an unanimated component."""
        fcurve = self.fcurves[component]
        if fcurve is None or not len(fcurve.keyframe_points):
            return getattr(self.pose_bone, self.property_name)[component]
        return _evaluate_keys(fcurve, frames)

    def describe(self, component: int) -> str:
        return f"{self.pose_bone.name} {self.property_name}[{component}]"


def _evaluate_keys(fcurve, frames: np.ndarray) -> list[float]:
    """The curve through the keys alone at ``frames``: its modifiers muted meanwhile, then restored."""
    modifiers = [modifier for modifier in fcurve.modifiers if not modifier.mute]
    for modifier in modifiers:
        modifier.mute = True
    try:
        return [fcurve.evaluate(float(frame)) for frame in frames]
    finally:
        for modifier in modifiers:
            modifier.mute = False


def _keyed_frames(fcurves, selected_only: bool) -> np.ndarray:
    """Frames (sorted ints) where any of ``fcurves`` has a key, each at its nearest frame."""
    frames = [_key_frames(fcurve, selected_only) for fcurve in fcurves]
    if not frames:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.concatenate(frames))).astype(np.int64)


def _key_frames(fcurve, selected_only: bool) -> np.ndarray:
    points = fcurve.keyframe_points
    coordinates = np.empty(2 * len(points))
    points.foreach_get("co", coordinates)
    frames = coordinates[0::2]
    if selected_only:
        selected = np.zeros(len(points), dtype=bool)
        points.foreach_get("select_control_point", selected)
        frames = frames[selected]
    return frames


def bone_channels(fcurves, pose_bone, property_name: str) -> Channels:
    data_path = pose_bone.path_from_id(property_name)
    size = len(REST_VALUES[property_name])
    return Channels(pose_bone, property_name, [fcurves.find(data_path, index=i) for i in range(size)], fcurves)


def keyed_frames(fcurves, pose_bones) -> np.ndarray:
    """Frames (sorted ints) where any of the bones has a key on its location or its rotation (in its rotation
    mode), read in one pass over the F-curves."""
    paths = {
        pose_bone.path_from_id(name) for pose_bone in pose_bones for name in ("location", rotation_property(pose_bone))
    }
    return _keyed_frames([fcurve for fcurve in fcurves if fcurve.data_path in paths], selected_only=False)


def bone_fcurves(fcurves, pose_bone) -> list:
    """Every F-curve of ``fcurves`` that animates ``pose_bone``."""
    prefix = pose_bone.path_from_id() + "."
    return [fcurve for fcurve in fcurves if fcurve.data_path.startswith(prefix)]


def _enum_value(struct, property_name: str, identifier: str) -> int:
    return struct.bl_rna.properties[property_name].enum_items[identifier].value


@dataclass(frozen=True)
class KeyStyle:
    """How new keys look: the user's defaults for new keys, and a keyframe type that tells them apart."""

    interpolation: str = "BEZIER"
    handle_type: str = "AUTO_CLAMPED"
    keyframe_type: str = "BREAKDOWN"

    @classmethod
    def from_preferences(cls, preferences) -> KeyStyle:
        edit = preferences.edit
        return cls(edit.keyframe_new_interpolation_type, edit.keyframe_new_handle_type)


@dataclass
class WriteLog:
    """What :func:`insert_keys` left alone, for the operator's report."""

    locked: list[str] = field(default_factory=list)  # each locked F-curve that was due new keys
    unlocked_with_locked: int = 0  # unlocked F-curves left alone because they belong to a locked one's rotation


_write_log: contextvars.ContextVar[WriteLog | None] = contextvars.ContextVar("motionmae_write_log", default=None)


@contextlib.contextmanager
def write_log():
    """Collects what :func:`insert_keys` leaves alone while the ``with`` block runs."""
    log = WriteLog()
    token = _write_log.set(log)
    try:
        yield log
    finally:
        _write_log.reset(token)


def insert_keys(
    channels: Channels, frames: np.ndarray, values: np.ndarray, style: KeyStyle, key_frames: np.ndarray = ()
) -> None:
    """Adds keys at ``frames`` (none of which may hold a key yet) with ``values`` (len(frames), components).

    ``key_frames`` are the frames the animator keyed the bone on: there each component ends up evaluating
    to exactly what it did before, with a key of its old value where the new keys would move it. A locked
    F-curve gets no keys, nor do the other components of its rotation.
    """
    if not len(frames):
        return
    locked = [
        component for component, fcurve in enumerate(channels.fcurves) if fcurve is not None and is_locked(fcurve)
    ]
    _log_locked(channels, locked)
    if locked and channels.components_belong_together:
        return
    key_frames = np.asarray(key_frames, dtype=np.int64)
    for component, fcurve in enumerate(channels.fcurves):
        if component in locked:
            continue
        unkeyed = key_frames[~np.isin(key_frames, _rounded_key_frames(fcurve))]
        old_values = np.broadcast_to(channels.component_values(component, unkeyed), unkeyed.shape)
        if fcurve is None:
            fcurve = new_fcurve(channels.collection, channels.data_path, component, channels.pose_bone.name)
            channels.fcurves[component] = fcurve
        _append_points(fcurve, frames, values[:, component], style)
        _hold_values(fcurve, unkeyed, old_values, style)


def is_locked(fcurve) -> bool:
    """Locked in the editors, itself or through its group: Blender's own keying refuses it."""
    return fcurve.lock or (fcurve.group is not None and fcurve.group.lock)


def _log_locked(channels: Channels, locked: list[int]) -> None:
    log = _write_log.get()
    if log is None or not locked:
        return
    log.locked += [channels.describe(component) for component in locked]
    if channels.components_belong_together:
        log.unlocked_with_locked += len(channels.fcurves) - len(locked)


def _rounded_key_frames(fcurve) -> np.ndarray:
    return np.zeros(0) if fcurve is None else np.round(_key_frames(fcurve, selected_only=False))


def _hold_values(fcurve, frames: np.ndarray, values: np.ndarray, style: KeyStyle) -> None:
    """Keys ``fcurve`` with ``values`` on those of ``frames`` where it has no key and no longer evaluates to them.

    A key moves the curve only between its neighbouring keys (and, through automatic handles, one key
    further), so this usually ends after one round; each round keys at least one more frame.
    """
    while len(frames):
        unkeyed = ~np.isin(frames, _rounded_key_frames(fcurve))
        moved = np.zeros(len(frames), dtype=bool)
        moved[unkeyed] = np.array(_evaluate_keys(fcurve, frames[unkeyed])) != values[unkeyed]
        if not moved.any():
            return
        _append_points(fcurve, frames[moved], values[moved], style)


def _append_points(fcurve, frames: np.ndarray, values: np.ndarray, style: KeyStyle) -> None:
    points = fcurve.keyframe_points
    old_count = len(points)
    coordinates = np.empty(2 * old_count)
    points.foreach_get("co", coordinates)
    points.add(len(frames))
    points.foreach_set("co", np.concatenate([coordinates, np.stack([frames, values], axis=-1).ravel()]))
    _set_style(points, old_count, style)
    # sorts the new points in among the old and recomputes automatic handles
    fcurve.update()


def _set_style(points, first: int, style: KeyStyle) -> None:
    """Gives the points from index ``first`` on ``style``'s interpolation, handles and keyframe type."""
    for attribute, identifier in (
        ("interpolation", style.interpolation),
        ("handle_left_type", style.handle_type),
        ("handle_right_type", style.handle_type),
        ("type", style.keyframe_type),
    ):
        settings = np.empty(len(points), dtype=np.int32)
        points.foreach_get(attribute, settings)
        settings[first:] = _enum_value(points[0], attribute, identifier)
        points.foreach_set(attribute, settings)


def keep_keys(fcurves, frames: np.ndarray, style: KeyStyle) -> None:
    """Deletes every key that is not on one of ``frames`` and styles the rest like an animator's keys.

    Turns motion capture, keyed on every frame, into the blocking an
    animator would key: for the batch command's ``--keys-every`` and for tests.
    """
    style = dataclasses.replace(style, keyframe_type="KEYFRAME")
    for fcurve in fcurves:
        points = fcurve.keyframe_points
        coordinates = np.empty(2 * len(points))
        points.foreach_get("co", coordinates)
        coordinates = coordinates.reshape(-1, 2)
        kept = coordinates[np.isin(np.round(coordinates[:, 0]), frames)]
        points.clear()
        points.add(len(kept))
        if len(kept):
            points.foreach_set("co", kept.ravel())
            _set_style(points, 0, style)
        fcurve.update()
