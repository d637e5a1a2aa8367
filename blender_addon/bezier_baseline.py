"""Blender's own interpolation of an animator's keys, measured in Blender.

The BN2-KEYS benchmark (docs/benchmark.md section 2) sets the model against what
Blender itself does with the same keys: cubic Bezier F-curves with
auto-clamped handles (the default for new keys), one F-curve per quaternion
component and per root location axis, evaluated by Blender, and the
quaternion normalised as Blender does when it poses a bone.
"""

from __future__ import annotations

import bpy
import numpy as np


def _fcurve_collection(action):
    """Where new F-curves go: the action itself before Blender 4.4, a channelbag of a slot after."""
    if hasattr(action, "layers") and not hasattr(action, "fcurves"):
        slot = action.slots.new(id_type="OBJECT", name="baseline")
        strip = action.layers.new("baseline").strips.new(type="KEYFRAME")
        return strip.channelbag(slot, ensure=True).fcurves
    return action.fcurves


def _bezier_curves(values: np.ndarray, keyed: np.ndarray, fcurves) -> np.ndarray:
    """values (T, C), keyed (T,) -> Blender's Bezier through the keyed values, (T, C)."""
    frames = np.flatnonzero(keyed)
    result = np.empty_like(values)
    for channel in range(values.shape[1]):
        fcurve = fcurves.new("baseline", index=len(fcurves))
        points = fcurve.keyframe_points
        points.add(len(frames))
        points.foreach_set("co", np.stack([frames, values[frames, channel]], axis=-1).astype(np.float32).ravel())
        for point in points:
            point.interpolation = "BEZIER"
            point.handle_left_type = point.handle_right_type = "AUTO_CLAMPED"
        fcurve.update()
        result[:, channel] = [fcurve.evaluate(frame) for frame in range(len(values))]
    return result


def blender_bezier_between_keys(
    root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Batched like :func:`motionmae_core.motion.baselines.interpolate_between_keys`:
    root_positions (..., T, 3), local_quaternions (..., T, J, 4), known (..., T, J)."""
    batch_shape = known.shape[:-2]
    num_frames, num_joints = known.shape[-2:]
    roots = root_positions.reshape((-1, num_frames, 3))
    quaternions = local_quaternions.reshape((-1, num_frames, num_joints, 4))
    known_flat = known.reshape((-1, num_frames, num_joints))
    out_roots, out_quaternions = roots.copy(), quaternions.copy()
    action = bpy.data.actions.new("motionmae_bezier_baseline")
    try:
        fcurves = _fcurve_collection(action)
        for n in range(len(known_flat)):
            # the animator's keys: a bone's quaternion is keyed on all four channels at once
            for joint in range(num_joints):
                if known_flat[n, :, joint].any():
                    out_quaternions[n, :, joint] = _bezier_curves(
                        quaternions[n, :, joint], known_flat[n, :, joint], fcurves
                    )
            if known_flat[n, :, 0].any():
                out_roots[n] = _bezier_curves(roots[n], known_flat[n, :, 0], fcurves)
            fcurves.clear()
    finally:
        bpy.data.actions.remove(action)
    out_quaternions /= np.maximum(np.linalg.norm(out_quaternions, axis=-1, keepdims=True), 1e-12)
    out_quaternions = np.where(known_flat[..., None], quaternions, out_quaternions)
    out_roots = np.where(known_flat[..., :1], roots, out_roots)
    return out_roots.reshape(batch_shape + (num_frames, 3)), out_quaternions.reshape(
        batch_shape + (num_frames, num_joints, 4)
    )
