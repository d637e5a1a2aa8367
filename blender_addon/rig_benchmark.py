"""The rig benchmark (issue 21): Fill Gaps on third-party rigs in real Blender, against the mocap it thins.

    python -m blender_addon.rig_benchmark [--clips PATTERN] [--k 5,10,20] [--method model|interpolation|both]
                                          [--json out.json] [--limit-frames N] [--data /tmp/motionmae-data]

Every clip with motion in ``rigs-dev/`` (Mixamo FBX and BVH, CMU, CC3/iClone,
HumanIK, MocapBank BVH, two Quaternius glTF clips) and three Bandai-Namco-2
test clips in rig variants (as imported; the armature turned and scaled like
an FBX import; resampled to 60 fps; in place; renamed to Mixamo's bone
names; the limbs twisted as another rig's conventions or an IK solver hold
the same motion; carried onto a generated Rigify rig, its limbs in FK and in
IK) is imported with Blender's own importers and keyed on every frame of
its first ``--limit-frames`` frames: that is the ground truth. The
animator's keys are the keys on every k-th frame (and the last), on every
F-curve, with Bezier, auto-clamped handles. Blender's own curves through them
(Bezier, and the same keys made linear) are set against the add-on's Fill
Gaps with the shipped model and with the add-on's model-free method (spline
interpolation, the ``interp`` columns), run on a copy of the
thinned action exactly as the add-on runs it. A refused fill is recorded with
its message instead of numbers.

Everything is scored on poses Blender evaluates (``scene.frame_set``), in
world space, on the head positions of the bones the model's bone map finds
(all bones of the armature where none is found), the same bones for every
method. Lengths are in units of the character's hip height (the median over
the ground truth's frames of the hips' height above the lowest scored head;
see :func:`body_size`): ``err_*`` is the mean joint
distance to the ground truth on the frames that hold no key; ``hips_jump``
the largest one-frame move of the hips, ``accel`` the mean joint
acceleration (hip heights per frame squared) and ``turns>30`` the number of
one-frame bone turns over 30 degrees, each also for the ground truth; of those
turns, ``new`` are the ones in a gap between keys where the ground truth does
not turn that bone so (a turn of the mocap within a gap, a flip of a bone's axes
say, is spread over the frames around it by any curve through the keys), and in
brackets by how many degrees the largest of them turns further than the ground
truth's largest turn of that bone in that gap (a run's foot turning 31 degrees in
a frame where the mocap's turns 29 is new, and +2.0).

This is benchmark code, not the add-on's: build_addon.py leaves it out of
the extension.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import io
import json
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from motionmae_core.evaluation import provenance

from . import bone_map, fill, keys, register, rigify, unregister
from .core import bvh, retarget

DEFAULT_DATA = Path("/tmp/motionmae-data")
RIGS_DEV = "rigs-dev"
BANDAI_2 = Path("bandai-namco") / "Bandai-Namco-Research-Motiondataset-2" / "data"
# test-split files (int(NNN) % 5 == 0): a walk, a wave and a run
BANDAI_CLIPS = ("dataset-2_walk_normal_005", "dataset-2_wave-both-hands_normal_005", "dataset-2_run_normal_005")
BANDAI_VARIANTS = ("imported", "fbx_like", "fps60", "in_place", "mixamo_names", "twisted", "rigify", "rigify_ik")
# the "twisted" variant: these bones turned about their own axes by TWIST_DEGREES, their children turned back
TWISTED_BONES = ("UpperArm_L", "UpperArm_R", "UpperLeg_L", "UpperLeg_R")
TWIST_DEGREES = 15.0
# the bones holding each limb's IK-FK switch on the rig Rigify generates from its human metarig
RIGIFY_LIMB_SWITCHES = ("upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L", "thigh_parent.R")
# a glTF file holds many clips: the ones benchmarked
GLTF_ACTIONS = {"quaternius_cyberpunk_Character.glb": ("Walk",), "quaternius_KnightCharacter.glb": ("Walking",)}
GLTF_FPS = 24  # glTF keys are in seconds; Quaternius clips are sampled at 24 Hz
METHODS = ("bezier", "linear", "model", "interpolation")
FILL_METHODS = {"model": ("model",), "interpolation": ("interpolation",), "both": ("model", "interpolation")}
TURN_DEGREES = 30.0
MIXAMO_NAMES = {
    "Hips": "Hips", "Spine": "Spine", "Chest": "Spine2", "Neck": "Neck", "Head": "Head",
    **{f"{part}_{s}": f"{side}{mixamo}" for s, side in (("L", "Left"), ("R", "Right")) for part, mixamo in (
        ("Shoulder", "Shoulder"), ("UpperArm", "Arm"), ("LowerArm", "ForeArm"), ("Hand", "Hand"),
        ("UpperLeg", "UpLeg"), ("LowerLeg", "Leg"), ("Foot", "Foot"), ("Toes", "ToeBase"))},
}  # fmt: skip


@dataclass(frozen=True)
class Clip:
    name: str
    path: Path
    variant: str = "imported"
    action: str = ""  # glTF: the clip to play

    @property
    def label(self) -> str:
        return self.name if self.variant == "imported" else f"{self.name}/{self.variant}"


@dataclass
class Pose:
    """World-space poses Blender evaluated: head positions (T, B, 3) and rotations (T, B, 3, 3)."""

    positions: np.ndarray
    rotations: np.ndarray


@dataclass
class Rig:
    """What is scored on an armature: the bones, which of them is the hips, and the body's size."""

    bones: list  # bone names
    indices: np.ndarray  # their indices in armature.pose.bones
    hips: int  # index into bones
    hip_height: float  # scene units, from the ground truth (body_size)
    bone_set: str  # "mapped": the bone map's bones; "all": every bone (no bone map found)


@dataclass
class Row:
    clip: Clip
    k: int
    fps: float
    frames: np.ndarray  # (T,) scene frames scored
    keyed: np.ndarray  # (T,) frames holding the animator's keys
    rig: Rig
    ground_truth: dict  # motion metrics of the ground truth
    sign_flips: int  # quaternion sign flips taken out of the imported keys
    results: dict = field(default_factory=dict)  # method -> metrics, or {"refused": message}
    frame_errors: dict = field(default_factory=dict)  # method -> (T,) mean joint distance per frame (hip heights)

    def value(self, method: str, metric: str):
        return self.results.get(method, {}).get(metric)

    def ratio(self, method: str, metric: str, reference: str):
        value = self.value(method, metric)
        base = self.ground_truth.get(metric) if reference == "gt" else self.value(reference, metric)
        if value is None or base is None or base == 0:
            return None
        return value / base


# ---------------------------------------------------------------- clips


def discover_clips(data: Path) -> list[Clip]:
    """Every third-party clip of rigs-dev (motionless ones are skipped once imported), then the BN2 variants."""
    clips = []
    for path in sorted((data / RIGS_DEV).rglob("*")):
        if path.suffix.lower() not in (".bvh", ".fbx", ".glb", ".gltf"):
            continue
        for action in GLTF_ACTIONS.get(path.name, ("",)):
            name = path.stem + (f"|{action}" if action else "")
            clips.append(Clip(name, path, action=action))
    for stem in BANDAI_CLIPS:
        path = data / BANDAI_2 / f"{stem}.bvh"
        if path.is_file():
            clips.extend(Clip(stem.removeprefix("dataset-2_"), path, variant) for variant in BANDAI_VARIANTS)
    return clips


def select_clips(clips: list[Clip], pattern: str | None) -> list[Clip]:
    if not pattern:
        return clips
    patterns = pattern.split(",")
    return [clip for clip in clips if any(fnmatch.fnmatch(clip.label, p) or fnmatch.fnmatch(clip.name, p)
                                          for p in patterns)]  # fmt: skip


@contextlib.contextmanager
def _quiet():
    """The importers print a line per bone; the table goes to stdout."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def import_clip(clip: Clip):
    """A fresh scene with the clip's armature, playing the clip's action."""
    import addon_utils  # Blender's, importable once bpy is

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    suffix = clip.path.suffix.lower()
    with _quiet():
        if suffix == ".bvh":
            addon_utils.enable("io_anim_bvh")
            options = dict(filepath=str(clip.path), rotate_mode="QUATERNION")
            if clip.variant == "fps60":
                scene.render.fps, scene.render.fps_base = 60, 1.0
                # the mocap's frames land on every other frame; key_every_frame interpolates between them
                bpy.ops.import_anim.bvh(**options, use_fps_scale=True, update_scene_fps=False)
            else:
                bpy.ops.import_anim.bvh(**options, update_scene_fps=True)
        elif suffix == ".fbx":
            bpy.ops.import_scene.fbx(filepath=str(clip.path))
        else:
            scene.render.fps, scene.render.fps_base = GLTF_FPS, 1.0
            bpy.ops.import_scene.gltf(filepath=str(clip.path))
    armatures = [obj for obj in scene.objects if obj.type == "ARMATURE"]
    if not armatures:
        return None
    armature = max(armatures, key=lambda obj: len(obj.data.bones))
    if clip.action:
        action = _gltf_action(clip.action, armature)
        armature.animation_data_create().action = action
        animation = armature.animation_data
        if getattr(animation, "action_slot", False) is None and action.slots:  # Blender 4.4 and later
            animation.action_slot = action.slots[0]
    return armature


def _gltf_action(name: str, armature):
    """The glTF clip's action: Blender 5.0 names it "<armature>|<clip>", 4.2 "<armature>|<clip>_<armature>"."""
    for action in bpy.data.actions:
        if action.name.rpartition("|")[2].removesuffix(f"_{armature.name}") == name:
            return action
    raise KeyError(f"no glTF clip {name!r}: the actions are {', '.join(a.name for a in bpy.data.actions)}")


def key_span(fcurves, limit_frames: int) -> tuple[int, int] | None:
    """(first, last) integer frames of the keys, at most ``limit_frames`` of them; None without motion."""
    frames, moving = [], False
    for fcurve in fcurves:
        coordinates = _coordinates(fcurve)
        if len(coordinates):
            frames.append(coordinates[:, 0])
            moving |= bool(np.ptp(coordinates[:, 1]) > 1e-6)
    if not frames or not moving:
        return None
    frames = np.round(np.concatenate(frames))
    first, last = int(frames.min()), int(frames.max())
    if last - first < 2:
        return None
    return first, min(last, first + limit_frames - 1)


def _coordinates(fcurve) -> np.ndarray:
    points = fcurve.keyframe_points
    coordinates = np.empty(2 * len(points))
    points.foreach_get("co", coordinates)
    return coordinates.reshape(-1, 2)


def _set_keys(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Replaces the F-curve's keys with linear keys (frames, values)."""
    points = fcurve.keyframe_points
    points.clear()
    points.add(len(frames))
    points.foreach_set("co", np.stack([frames, values], axis=-1).astype(np.float64).ravel())
    linear = points[0].bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    points.foreach_set("interpolation", np.full(len(frames), linear, dtype=np.int32))
    fcurve.update()


def continuous_quaternion_keys(fcurves) -> int:
    """Makes each bone's quaternion keys sign-continuous (the same poses); returns how many flips that took.

    Importers convert every frame on its own; a key on the other sign from its neighbour makes any curve
    between them (the importer's linear ones at 60 fps, the thinned Bezier ones) swing through a wrong
    rotation, which no animator's keys do."""
    groups: dict[str, dict] = {}
    for fcurve in fcurves:
        if fcurve.data_path.endswith("rotation_quaternion") and len(fcurve.keyframe_points):
            groups.setdefault(fcurve.data_path, {})[fcurve.array_index] = fcurve
    flips = 0
    for group in groups.values():
        if len(group) != 4:
            continue
        coordinates = [_coordinates(group[index]) for index in range(4)]
        frames = coordinates[0][:, 0]
        if any(len(c) != len(frames) or not np.array_equal(c[:, 0], frames) for c in coordinates):
            continue  # keys on different frames: not an importer's
        quaternions = np.stack([c[:, 1] for c in coordinates], axis=-1)
        negative = np.sum(quaternions[1:] * quaternions[:-1], axis=-1) < 0
        if negative.any():
            flips += int(negative.sum())
            signs = np.concatenate([[1.0], np.where(np.cumsum(negative) % 2 == 1, -1.0, 1.0)])
            for index in range(4):
                _set_keys(group[index], frames, quaternions[:, index] * signs)
    return flips


def key_every_frame(fcurves, first: int, last: int) -> None:
    """The ground truth: a key on every frame first..last on every F-curve, the imported curve's value there."""
    frames = np.arange(first, last + 1, dtype=np.float64)
    for fcurve in fcurves:
        if len(fcurve.keyframe_points):
            _set_keys(fcurve, frames, np.array([fcurve.evaluate(frame) for frame in frames]))


# ---------------------------------------------------------------- rig variants


def _fbx_like(armature, fcurves) -> None:
    """The same character in the world, stored as Mixamo's FBX files import: the object turned 90 degrees about
    X and scaled by 0.01, the bones Y up in centimetres, so the location keys grow a hundredfold."""
    from mathutils import Matrix

    world = Matrix.Rotation(np.pi / 2, 4, "X") @ Matrix.Scale(0.01, 4)
    armature.data.transform(world.inverted())
    armature.matrix_world = world @ armature.matrix_world
    for fcurve in fcurves:
        if fcurve.data_path.endswith(".location"):
            coordinates = _coordinates(fcurve)
            _set_keys(fcurve, coordinates[:, 0], coordinates[:, 1] * 100.0)


def _in_place(armature, fcurves, hips: str, first: int, last: int) -> None:
    """Takes the hips' horizontal travel (world X and Y) out of its location keys."""
    scene, pose_bone = bpy.context.scene, armature.pose.bones[hips]
    channels = keys.bone_channels(fcurves, pose_bone, "location")
    frames = np.arange(first, last + 1)
    locations = channels.values(frames)
    start = None
    for row, frame in enumerate(frames):
        scene.frame_set(int(frame))
        world = np.array(armature.matrix_world)
        head = world[:3, :3] @ np.array(pose_bone.head) + world[:3, 3]
        start = head if start is None else start
        travel = np.array([head[0] - start[0], head[1] - start[1], 0.0])
        # the location key moves the head along the bone's frame without its own transform
        frame_axes = (np.array(pose_bone.matrix) @ np.linalg.inv(np.array(pose_bone.matrix_basis)))[:3, :3]
        locations[row] -= np.linalg.solve(world[:3, :3] @ frame_axes, travel)
    for component, fcurve in enumerate(channels.fcurves):
        if fcurve is not None:
            _set_keys(fcurve, frames.astype(np.float64), locations[:, component])


def _twisted(armature, fcurves, first: int, last: int) -> None:
    """The same motion held in other twist conventions: each of TWISTED_BONES turned about its own axis (Y, to
    its child's head) by TWIST_DEGREES on every frame and its child turned back, rotation and location, so that
    every bone's head and its child's orientation stay where they were (a Rigify leg in IK holds Bandai-Namco's
    walk with its thighs twisted by 12 degrees)."""
    from mathutils import Quaternion, Vector

    frames = np.arange(first, last + 1)
    key_frames = frames.astype(np.float64)
    twist = Quaternion((0.0, 1.0, 0.0), np.radians(TWIST_DEGREES))
    for name in TWISTED_BONES:
        bone = armature.data.bones[name]
        (child,) = bone.children
        in_parent = (bone.matrix_local.inverted() @ child.matrix_local).to_quaternion()
        back = in_parent.inverted() @ twist.inverted() @ in_parent  # the twist undone, in the child's rest frame
        for pose_bone, change in ((armature.pose.bones[name], None), (armature.pose.bones[child.name], back)):
            rotation = keys.bone_channels(fcurves, pose_bone, "rotation_quaternion")
            values = rotation.values(frames)
            turned = np.array([Quaternion(q) @ twist if change is None else change @ Quaternion(q) for q in values])
            for component, fcurve in enumerate(rotation.fcurves):
                _set_keys(fcurve, key_frames, turned[:, component])
            location = keys.bone_channels(fcurves, pose_bone, "location")
            if change is not None and any(fcurve is not None for fcurve in location.fcurves):
                moved = np.array([change @ Vector(v) for v in location.values(frames)])
                for component, fcurve in enumerate(location.fcurves):
                    if fcurve is not None:
                        _set_keys(fcurve, key_frames, moved[:, component])


def _mixamo_names(armature) -> None:
    """Mixamo's bone names; Blender renames the F-curves' paths with the bones."""
    for bone in armature.data.bones:
        if bone.name in MIXAMO_NAMES:
            bone.name = "mixamorig:" + MIXAMO_NAMES[bone.name]


def _rigify(source, clip: Clip, first: int, last: int):
    """The clip carried onto the rig Rigify generates from its human metarig: the limbs in FK (``rigify``) or
    left in IK as Rigify makes them (``rigify_ik``, the left arm with its pole), the controls keyed on every
    frame so that the deform bones move as the mocap's joints do, as near as the rig goes (the source
    armature and the metarig deleted)."""
    import addon_utils

    scene = bpy.context.scene
    with _quiet():
        addon_utils.enable("rigify", default_set=True)
        bpy.ops.object.armature_human_metarig_add()
        metarig = bpy.context.active_object
        bpy.ops.pose.rigify_generate()
    armature = next(obj for obj in scene.objects if obj.type == "ARMATURE" and obj not in (metarig, source))
    for switch in RIGIFY_LIMB_SWITCHES:
        armature.pose.bones[switch]["IK_FK"] = rigify.IK if clip.variant == "rigify_ik" else rigify.FK
    if clip.variant == "rigify_ik":  # one arm placed by its pole, the other limbs by their plane controls
        armature.pose.bones[RIGIFY_LIMB_SWITCHES[0]]["pole_vector"] = True
    for obj in (source, metarig):
        bpy.data.objects.remove(obj)
    motion = bvh.read_bvh(clip.path)
    frames = np.arange(first, last + 1)
    bones = bone_map.map_joints_to_bones(motion.skeleton, armature)
    take = rigify.read_take(armature, scene, bones, frames[:1])
    followed = take.rig
    mapping = retarget.align_rest_poses(
        followed, motion.skeleton, [followed.index(bone) if bone else -1 for bone in take.joint_bones]
    )
    rows = frames - first  # the importer puts the file's first frame on the first key
    quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (len(frames), len(followed.names), 1))
    locations = np.zeros((len(frames), len(followed.names), 3))
    pose, root_locations = retarget.model_to_rig(
        mapping, motion.root_positions[rows], motion.local_quaternions[rows], quaternions, locations
    )
    quaternions[:, mapping.joint_bones[mapping.mapped]] = pose[:, mapping.mapped]
    locations[:, mapping.joint_bones[0]] = root_locations
    solved = rigify.solve_controls(scene, take, frames, retarget.basis_to_pose(followed, quaternions, locations))
    armature.animation_data_create()
    pose_bones = armature.pose.bones
    for row, frame in enumerate(frames):
        for channel, values in zip(take.channels, solved, strict=True):
            pose_bone = pose_bones[channel.control]
            setattr(pose_bone, channel.property_name, values[row])
            pose_bone.keyframe_insert(channel.property_name, frame=int(frame))
    return armature


def make_variant(clip: Clip, armature, fcurves, first: int, last: int):
    """The armature the variant scores: ``armature`` changed in place, or the Rigify rig its motion drives."""
    if clip.variant == "fbx_like":
        _fbx_like(armature, fcurves)
    elif clip.variant == "in_place":
        _in_place(armature, fcurves, "Hips", first, last)
    elif clip.variant == "mixamo_names":
        _mixamo_names(armature)
    elif clip.variant == "twisted":
        _twisted(armature, fcurves, first, last)
    elif clip.variant in ("rigify", "rigify_ik"):
        return _rigify(armature, clip, first, last)
    return armature


# ---------------------------------------------------------------- scoring


def scored_rig(armature, model) -> Rig:
    """The bones the model's bone map finds, hips first; every bone, the motion's root first, where the map
    finds no hips (or there is no model)."""
    names = list(armature.pose.bones.keys())
    mapped = []
    if model is not None:
        with contextlib.suppress(bone_map.BoneMapError):
            mapped = bone_map.map_joints_to_bones(model.skeleton, armature)
    if mapped and mapped[0]:
        bone_set, bones = "mapped", list(dict.fromkeys(bone for bone in mapped if bone))
    else:
        root = bone_map.armature_skeleton(armature, keys.action_fcurves(armature)).names[0]
        bone_set, bones = "all", [root] + [name for name in names if name != root]
    return Rig(bones, np.array([names.index(bone) for bone in bones]), 0, 1.0, bone_set)


def body_size(truth: Pose, rig: Rig) -> float:
    """The character's hip height in scene units: the median over the ground truth's frames of the hips'
    height above the lowest scored head (rest poses are no guide: Bandai-Namco's lies along X). Where the
    hips bone is no higher than a fifth of the body (a root bone on the floor), half the body's height."""
    heights = truth.positions[..., 2]
    hips = float(np.median(heights[:, rig.hips] - heights.min(axis=1)))
    extent = float(np.median(np.ptp(heights, axis=1)))
    return hips if hips > 0.2 * extent else 0.5 * extent or 1.0


def evaluate_pose(armature, action, frames: np.ndarray, rig: Rig) -> Pose:
    """The armature posed by ``action`` on each frame, as Blender evaluates it, in world space."""
    armature.animation_data.action = action
    scene, pose_bones = bpy.context.scene, armature.pose.bones
    buffer = np.empty(len(pose_bones) * 16, dtype=np.float32)
    matrices = np.empty((len(frames), len(rig.bones), 4, 4))
    for row, frame in enumerate(frames):
        scene.frame_set(int(frame))
        pose_bones.foreach_get("matrix", buffer)  # column-major 4x4 per bone, in armature space
        armature_space = buffer.reshape(-1, 4, 4).transpose(0, 2, 1)[rig.indices]
        matrices[row] = np.array(armature.matrix_world) @ armature_space
    rotations = matrices[..., :3, :3] / np.linalg.norm(matrices[..., :3, :3], axis=-2, keepdims=True)
    return Pose(matrices[..., :3, 3], rotations)


def frame_errors(pose: Pose, truth: Pose, hip_height: float) -> np.ndarray:
    """(T,) the mean distance of the bones' heads to the truth's, in hip heights."""
    return np.linalg.norm(pose.positions - truth.positions, axis=-1).mean(axis=-1) / hip_height


def one_frame_turn_degrees(pose: Pose) -> np.ndarray:
    """(T - 1, B) how far each bone turns from one frame to the next, in degrees."""
    turns = np.einsum("tbji,tbjk->tbik", pose.rotations[:-1], pose.rotations[1:])
    cosines = np.clip((np.trace(turns, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cosines))


def one_frame_turns(pose: Pose) -> np.ndarray:
    """(T - 1, B) whether each bone turns by more than TURN_DEGREES from one frame to the next."""
    return one_frame_turn_degrees(pose) > TURN_DEGREES


def motion_metrics(pose: Pose, rig: Rig) -> dict:
    """How the motion moves: the largest one-frame hips move and the mean joint acceleration (hip heights,
    per frame and per frame squared), and the number of one-frame bone turns over TURN_DEGREES."""
    positions = pose.positions / rig.hip_height
    hips_moves = np.linalg.norm(np.diff(positions[:, rig.hips], axis=0), axis=-1)
    acceleration = np.linalg.norm(positions[2:] - 2.0 * positions[1:-1] + positions[:-2], axis=-1)
    return {
        "hips_jump": float(hips_moves.max()) if len(hips_moves) else 0.0,
        "accel": float(acceleration.mean()) if acceleration.size else 0.0,
        "turns30": int(one_frame_turns(pose).sum()),
    }


def new_turns(pose: Pose, truth: Pose, keyed: np.ndarray) -> tuple[int, float]:
    """The one-frame turns over TURN_DEGREES of a bone in a gap between keys (the steps from one key to the
    next) where the ground truth has none of that bone, and by how many degrees the largest of them exceeds
    the ground truth's largest turn of its bone in its gap (0 without new turns)."""
    gap = np.cumsum(keyed)[:-1]  # per step from frame t to t + 1: the keys at or before t
    truth_degrees = one_frame_turn_degrees(truth)
    truth_largest_in_gap = np.zeros((gap.max() + 1, truth_degrees.shape[1]))
    np.maximum.at(truth_largest_in_gap, gap, truth_degrees)
    degrees, truth_largest = one_frame_turn_degrees(pose), truth_largest_in_gap[gap]
    new = (degrees > TURN_DEGREES) & (truth_largest <= TURN_DEGREES)
    excess = float((degrees - truth_largest)[new].max()) if new.any() else 0.0
    return int(new.sum()), excess


# ---------------------------------------------------------------- one clip


def animator_key_frames(first: int, last: int, k: int) -> np.ndarray:
    return np.union1d(np.arange(first, last + 1, k), [last])


def _thinned_copy(ground_truth, armature, key_frames: np.ndarray, interpolation: str):
    """A copy of the ground truth's action, keyed only on ``key_frames`` like an animator's keys,
    assigned to the armature."""
    action = ground_truth.copy()
    armature.animation_data.action = action
    keys.keep_keys(keys.action_fcurves(armature), key_frames, keys.KeyStyle(interpolation=interpolation))
    return action


def _result(pose: Pose, truth: Pose, rig: Rig, keyed: np.ndarray, row: Row, method: str) -> None:
    errors = frame_errors(pose, truth, rig.hip_height)
    row.frame_errors[method] = errors
    count, excess = new_turns(pose, truth, keyed)
    row.results[method] = {
        "error": float(errors[~keyed].mean()),
        **motion_metrics(pose, rig),
        "new_turns30": count,
        "new_turns30_excess_degrees": excess,
    }


def run_clip(clip: Clip, ks, fill_methods, model, limit_frames: int) -> tuple[list[Row], str | None]:
    """The rows of one clip, one per k; or why it was skipped."""
    armature = import_clip(clip)
    if armature is None:
        return [], "no armature"
    fcurves = keys.action_fcurves(armature)
    span = key_span(fcurves, limit_frames) if fcurves is not None else None
    if span is None:
        return [], "no motion"
    first, last = span
    flips = continuous_quaternion_keys(fcurves)
    key_every_frame(fcurves, first, last)
    armature = make_variant(clip, armature, keys.action_fcurves(armature), first, last)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    rig = scored_rig(armature, model)
    frames = np.arange(first, last + 1)
    ground_truth = armature.animation_data.action
    truth = evaluate_pose(armature, ground_truth, frames, rig)
    rig.hip_height = body_size(truth, rig)
    truth_metrics = motion_metrics(truth, rig)
    rows = []
    for k in ks:
        key_frames = animator_key_frames(first, last, k)
        row = Row(clip, k, fps, frames, np.isin(frames, key_frames), rig, truth_metrics, flips)
        for method, interpolation in (("bezier", "BEZIER"), ("linear", "LINEAR")):
            action = _thinned_copy(ground_truth, armature, key_frames, interpolation)
            _result(evaluate_pose(armature, action, frames, rig), truth, rig, row.keyed, row, method)
            bpy.data.actions.remove(action)
        for method in fill_methods:
            action = _thinned_copy(ground_truth, armature, key_frames, "BEZIER")
            start = time.perf_counter()
            try:
                with _quiet():
                    fill.fill_gaps(armature, scene, method=model if method == "model" else "spline")
            except fill.MotionMAEError as error:
                row.results[method] = {"refused": str(error)}
            except Exception as error:  # a crash on some rig is a finding of the benchmark, not its end
                row.results[method] = {"refused": f"crashed: {type(error).__name__}: {error}"}
            else:
                seconds = time.perf_counter() - start  # Fill Gaps as the animator waits for it, read and keys included
                _result(evaluate_pose(armature, action, frames, rig), truth, rig, row.keyed, row, method)
                row.results[method]["seconds"] = seconds
            bpy.data.actions.remove(action)
        armature.animation_data.action = ground_truth
        rows.append(row)
    return rows, None


# ---------------------------------------------------------------- output

COLUMNS = (
    ("clip", "clip"),
    ("k", "k"),
    ("fps", "fps"),
    ("err_bezier", "err_bezier"),
    ("err_linear", "err_linear"),
    ("err_model", "err_model"),
    ("err_interp", "err_interp"),
    ("model/bezier", "model/bezier"),
    ("model/linear", "model/linear"),
    ("hips_jump", "hips_jump model/gt"),
    ("accel", "accel model/gt"),
    ("turns", "turns>30 model (gt) new"),
)


def _number(value, digits=4) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _error_cell(row: Row, method: str, notes: dict) -> str:
    result = row.results.get(method)
    if result is None:
        return "-"
    if "refused" in result:
        number = notes.setdefault(result["refused"], len(notes) + 1)
        return f"refused[{number}]"
    return _number(result["error"])


def table_cells(row: Row, notes: dict) -> dict:
    model = row.results.get("model", {})
    turns = "-"
    if "turns30" in model:
        turns = f"{model['turns30']} ({row.ground_truth['turns30']}) {model['new_turns30']}"
        if model["new_turns30"]:
            turns += f" (+{model['new_turns30_excess_degrees']:.1f})"
    return {
        "clip": row.clip.label,
        "k": str(row.k),
        "fps": f"{row.fps:.4g}",
        "err_bezier": _error_cell(row, "bezier", notes),
        "err_linear": _error_cell(row, "linear", notes),
        "err_model": _error_cell(row, "model", notes),
        "err_interp": _error_cell(row, "interpolation", notes),
        "model/bezier": _number(row.ratio("model", "error", "bezier"), 2),
        "model/linear": _number(row.ratio("model", "error", "linear"), 2),
        "hips_jump": _number(row.ratio("model", "hips_jump", "gt"), 2),
        "accel": _number(row.ratio("model", "accel", "gt"), 2),
        "turns": turns,
    }


def format_table(rows: list[Row]) -> str:
    notes: dict[str, int] = {}
    cells = [table_cells(row, notes) for row in rows]
    widths = {key: max([len(title)] + [len(cell[key]) for cell in cells]) for key, title in COLUMNS}
    lines = ["  ".join(title.rjust(widths[key]) if key != "clip" else title.ljust(widths[key])
                       for key, title in COLUMNS)]  # fmt: skip
    lines.append("  ".join("-" * widths[key] for key, _ in COLUMNS))
    for cell in cells:
        lines.append("  ".join(cell[key].ljust(widths[key]) if key == "clip" else cell[key].rjust(widths[key])
                               for key, _ in COLUMNS))  # fmt: skip
    for message, number in notes.items():
        # the add-on's advice on fixing a bone map is the same for every rig: the JSON keeps it
        lines.append(f"[{number}] {message.split(': pick their bones')[0]}")
    return "\n".join(lines)


def summary(rows: list[Row], ks) -> dict:
    """Per k: the median model/bezier error ratio, and the clips where the model is at most Bezier's error."""
    result = {}
    for k in ks:
        ratios = [(row.clip.label, row.ratio("model", "error", "bezier")) for row in rows if row.k == k]
        ratios = [(label, ratio) for label, ratio in ratios if ratio is not None]
        interpolation = [row.ratio("interpolation", "error", "bezier") for row in rows if row.k == k]
        interpolation = [ratio for ratio in interpolation if ratio is not None]
        result[str(k)] = {
            "rows": sum(row.k == k for row in rows),
            "model_rows": len(ratios),
            "median_model_over_bezier": statistics.median([r for _, r in ratios]) if ratios else None,
            "median_interpolation_over_bezier": statistics.median(interpolation) if interpolation else None,
            "model_at_most_bezier": [label for label, ratio in ratios if ratio <= 1.0],
        }
    return result


def format_summary(result: dict) -> str:
    lines = []
    for k, entry in result.items():
        better = entry["model_at_most_bezier"]
        lines.append(
            f"k={k}: median model/bezier {_number(entry['median_model_over_bezier'], 3)} over {entry['model_rows']} "
            f"of {entry['rows']} rows (interpolation/bezier {_number(entry['median_interpolation_over_bezier'], 3)}); "
            f"model <= bezier on {len(better)}: {', '.join(better) or 'none'}"
        )
    return "\n".join(lines)


def row_json(row: Row) -> dict:
    return {
        "clip": row.clip.name,
        "variant": row.clip.variant,
        "file": row.clip.path.name,
        "k": row.k,
        "fps": row.fps,
        "frames": len(row.frames),
        "first_frame": int(row.frames[0]),
        "key_frames": int(row.keyed.sum()),
        "bones_scored": len(row.rig.bones),
        "bone_set": row.rig.bone_set,
        "hip_height": row.rig.hip_height,
        "quaternion_sign_flips": row.sign_flips,
        "gt": row.ground_truth,
        **{method: row.results.get(method) for method in METHODS},
        "ratios": {
            "model/bezier": row.ratio("model", "error", "bezier"),
            "model/linear": row.ratio("model", "error", "linear"),
            "interpolation/bezier": row.ratio("interpolation", "error", "bezier"),
            "hips_jump model/gt": row.ratio("model", "hips_jump", "gt"),
            "accel model/gt": row.ratio("model", "accel", "gt"),
        },
    }


def benchmark_json(rows: list[Row], ks, skipped: dict, options: dict) -> dict:
    return {
        "benchmark": "rigs",
        "version": 1,
        "units": "lengths in hip heights (the hips' median height above the lowest scored bone head); "
        "error on frames without keys; accel per frame squared",
        "options": options,
        "rows": [row_json(row) for row in rows],
        "summary": summary(rows, ks),
        "skipped": skipped,
    }


# ---------------------------------------------------------------- command


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m blender_addon.rig_benchmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", help="only clips whose name or name/variant matches (fnmatch; commas: any of)")
    parser.add_argument("--k", default="5,10,20", help="key every k-th frame; comma-separated (default 5,10,20)")
    parser.add_argument("--method", choices=sorted(FILL_METHODS), default="both", help="which fills to run")
    parser.add_argument("--json", type=Path, help="also write the numbers to this JSON file")
    parser.add_argument("--limit-frames", type=int, default=300, help="score the first N frames (default 300)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"the unpacked data (default {DEFAULT_DATA})")
    return parser


def run(clips, ks, fill_methods, limit_frames: int, log=sys.stderr) -> tuple[list[Row], dict]:
    """Every clip's rows; clips that had nothing to score, with the reason."""
    model = fill.resolve_method("")
    if isinstance(model, str):  # a checkout without weights
        model = None
        fill_methods = tuple(method for method in fill_methods if method != "model")
    rows, skipped = [], {}
    for clip in clips:
        start = time.perf_counter()
        clip_rows, reason = run_clip(clip, ks, fill_methods, model, limit_frames)
        rows.extend(clip_rows)
        if reason:
            skipped[clip.label] = reason
        print(f"{clip.label}: {reason or f'{len(clip_rows)} rows'} ({time.perf_counter() - start:.1f} s)", file=log)
    return rows, skipped


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    ks = [int(k) for k in args.k.split(",")]
    clips = select_clips(discover_clips(args.data), args.clips)
    if not clips:
        print(f"error: no clips under {args.data} match {args.clips!r}", file=sys.stderr)
        return 1
    register()
    try:
        rows, skipped = run(clips, ks, FILL_METHODS[args.method], args.limit_frames)
    finally:
        unregister()
    print(f"bpy {bpy.app.version_string}; commit {provenance.git_commit()}; hardware: {provenance.hardware()}")
    print(format_table(rows))
    print()
    print(format_summary(summary(rows, ks)))
    for label, reason in skipped.items():
        print(f"skipped {label}: {reason}")
    if args.json:
        options = {"k": ks, "method": args.method, "limit_frames": args.limit_frames, "clips": args.clips}
        args.json.write_text(json.dumps(benchmark_json(rows, ks, skipped, options), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
