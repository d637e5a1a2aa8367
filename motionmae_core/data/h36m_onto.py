"""Human3.6M's motion carried onto another skeleton (Bandai-Namco's), for training a model of that skeleton.

Human3.6M holds motions Bandai-Namco lacks (sitting, eating, phoning, greeting, walking a dog: 7 actors, 15
actions, about 3.6 M frames at 50 Hz). Each file becomes a clip of the target skeleton at its frame rate
through the add-on's own numpy retarget (:mod:`motionmae_core.motion.retarget`): Human3.6M's skeleton stands
as a rig whose rest pose is its mean walking pose (its zero pose holds the arms straight up, where the
smallest turn onto the target's arms is undefined), each target joint driven by the Human3.6M joint of the
same part. Every mapped bone then points as Human3.6M's does, frame by frame; the target's proportions stay.

Two things the release leaves to be set: which way is up (its root is integrated from per-frame changes in
the first frame's pelvis axes, so a whole take leans by that pelvis's tilt, 10-30 degrees) and where the
floor is (the take starts at the origin). Up is the normal of the plane the root travels in where the take
travels far enough to tell, else the mean direction from the feet to the head over the take's most
stretched-out frames (on 44 walking takes those two agree to 2.7 degrees, median); the floor is put where the
target data's lowest joint is on most frames.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..motion import retarget, rotations
from ..motion.skeleton import Motion, Skeleton, forward_kinematics, forward_kinematics_quaternion
from . import h36m, windows

# the Human3.6M joint that drives each Bandai-Namco joint (their left and right are the performer's)
BANDAI_NAMCO_JOINTS = {
    "Hips": "Hips",
    "Spine": "Spine",
    "Chest": "Spine1",
    "Neck": "Neck",
    "Head": "Head",
    "Shoulder_L": "LeftShoulder",
    "UpperArm_L": "LeftArm",
    "LowerArm_L": "LeftForeArm",
    "Hand_L": "LeftHand",
    "Shoulder_R": "RightShoulder",
    "UpperArm_R": "RightArm",
    "LowerArm_R": "RightForeArm",
    "Hand_R": "RightHand",
    "UpperLeg_L": "LeftUpLeg",
    "LowerLeg_L": "LeftLeg",
    "Foot_L": "LeftFoot",
    "Toes_L": "LeftToeBase",
    "UpperLeg_R": "RightUpLeg",
    "LowerLeg_R": "RightLeg",
    "Foot_R": "RightFoot",
    "Toes_R": "RightToeBase",
}
REST_POSE_TAKE = "S1/walking_1.txt"  # whose mean pose is the rig's rest pose
TEST_SUBJECT = "S5"  # Human3.6M's usual test subject: its takes go to the test split
# a take travels far enough to tell up by its root's path where the path's second spread (RMS, mm) is this
# large and its third at most this share of it (a flat path)
TRAVEL_TO_TELL_UP = 150.0
FLAT_PATH = 0.1
STRETCHED_OUT_SHARE = 0.2  # the share of a take's frames, most stretched out, that tell up without travel
FLOOR_PERCENTILE = 5.0  # the lowest joint's height on all but this percentage of frames is the floor's
MEAN_POSE_FRAMES = 20000  # frames of the target data its rotations' axes and mean are taken over
TWIST_STEPS = 720  # the twists tried per joint, half a degree apart
HINGES = ("LowerLeg_L", "LowerLeg_R", "LowerArm_L", "LowerArm_R")  # knees and elbows
HINGE_ANGLE = 0.3  # radians: the turns that tell a hinge's axis


@dataclass(frozen=True)
class H36MOnto:
    """How Human3.6M motion becomes the target skeleton's: the rig standing for Human3.6M's skeleton at
    its rest pose, that pose's local rotations (J_h36m, 4), and the retarget onto the target."""

    rest_local: np.ndarray
    retarget: retarget.Retarget
    floor_height: float  # target units: the target data's lowest joint height on most frames


def mean_pose(local_quaternions: np.ndarray, from_joint: int = 0) -> np.ndarray:
    """(J, 4) a motion's mean local rotations (T, J, 4), from ``from_joint`` on (those before the identity:
    the root's, for Human3.6M's rest pose with the arms down)."""
    quaternions = local_quaternions * np.sign((local_quaternions * local_quaternions[:1]).sum(axis=-1, keepdims=True))
    mean = rotations.normalize_quaternion(quaternions.mean(axis=0))
    mean[:from_joint] = [1.0, 0.0, 0.0, 0.0]
    return mean


def h36m_rig(rest_local: np.ndarray) -> retarget.Rig:
    """Human3.6M's skeleton as an armature at ``rest_local``: bones at the joints, each pointing at its
    farthest child (a joint without one along its own Y axis), axes as the BVH importer turns them."""
    skeleton = h36m.h36m_skeleton()
    globals_, heads = forward_kinematics(rotations.quaternion_to_matrix(rest_local), np.zeros(3), skeleton)
    tails = heads.copy()
    for joint in range(skeleton.num_joints):
        children = skeleton.children(joint)
        if children:
            tails[joint] = heads[max(children, key=lambda child: np.linalg.norm(skeleton.offsets[child]))]
        if np.linalg.norm(tails[joint] - heads[joint]) < 1e-6:
            tails[joint] = heads[joint] + globals_[joint] @ [0.0, 10.0, 0.0]
    to_armature = retarget.ARMATURE_FROM_MODEL
    rest = np.tile(np.eye(4), (skeleton.num_joints, 1, 1))
    rest[:, :3, :3] = to_armature @ globals_
    rest[:, :3, 3] = heads @ to_armature.T
    return retarget.Rig(skeleton.names, skeleton.parents, rest, tails @ to_armature.T)


def h36m_onto(target: Skeleton, rest_take: Motion, floor_height: float, target_rotations=None) -> H36MOnto:
    """The retarget of Human3.6M onto ``target`` (Bandai-Namco's joints), at ``rest_take``'s mean pose;
    with ``target_rotations`` (T, J, 4), local rotations of the target data, each joint's reference
    twisted about its bone to match them (:func:`twisted_to_match`)."""
    rest_local = mean_pose(rest_take.local_quaternions, 1)
    rig = h36m_rig(rest_local)
    joint_bones = np.array([rig.index(BANDAI_NAMCO_JOINTS[name]) for name in target.names])
    onto = H36MOnto(rest_local, retarget.align_rest_poses(rig, target, joint_bones), floor_height)
    if target_rotations is None:
        return onto
    _, carried = carry_onto(onto, rest_take, rest_take.frame_time)
    return dataclasses.replace(onto, retarget=twisted_to_match(onto.retarget, carried, target_rotations))


def twisted_to_match(onto: retarget.Retarget, carried: np.ndarray, target: np.ndarray) -> retarget.Retarget:
    """The retarget with each joint's reference rotation turned about its bone (towards its one child),
    so that the carried motion's local rotations (T, J, 4) hold to the target data's (T', J, 4) axes.

    Positions tell nothing of such a twist, but the local rotations hold it: a knee whose thigh's axes
    are twisted from the target data's bends about another axis of its own, and a model trained on both
    would learn two conventions for one joint. A joint above a hinge (HINGES) takes the twist that lines
    up the hinge's axis and the hinge keeps it, the others take the one that brings their mean rotation
    closest; joints with several children (hips, chest) keep theirs."""
    skeleton = onto.skeleton
    twists = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (skeleton.num_joints, 1))
    angles = np.linspace(-np.pi, np.pi, TWIST_STEPS, endpoint=False)
    choices = np.full(skeleton.num_joints, TWIST_STEPS // 2)  # the index of no twist
    carried_mean, target_mean = mean_pose(carried), mean_pose(target)
    for joint in range(skeleton.num_joints):
        children = skeleton.children(joint)
        bone = skeleton.offsets[children[0]] if len(children) == 1 else skeleton.end_sites.get(joint)
        if len(children) > 1 or bone is None or np.linalg.norm(bone) < 1e-9:
            continue
        parent = skeleton.parents[joint]
        parent_twist = twists[parent] if parent >= 0 else twists[joint]
        candidates = rotations.axis_angle_to_quaternion(angles[:, None] * (bone / np.linalg.norm(bone)))
        if skeleton.names[joint] in HINGES:  # as much twist as above (its bones are about in line)
            choices[joint] = choices[parent]
        elif children and skeleton.names[children[0]] in HINGES:
            # the twist carries on into the hinge below, whose axis it turns about the bone
            hinge = children[0]
            axes = rotations.quaternion_apply(rotations.quaternion_invert(candidates), _hinge_axis(carried[:, hinge]))
            choices[joint] = np.argmax(axes @ _hinge_axis(target[:, hinge]))
        else:
            turned = rotations.quaternion_multiply(
                rotations.quaternion_multiply(rotations.quaternion_invert(parent_twist), carried_mean[joint]),
                candidates,
            )
            choices[joint] = np.argmax(np.abs(turned @ target_mean[joint]))
        twists[joint] = candidates[choices[joint]]
    reference = rotations.quaternion_multiply(onto.reference_pose, twists)
    return dataclasses.replace(onto, reference_pose=reference)


def _hinge_axis(quaternions: np.ndarray) -> np.ndarray:
    """(3,) the axis a joint's rotations (T, 4) turn about most, signed as their mean turn."""
    axis_angles = rotations.quaternion_to_axis_angle(rotations.standardize_quaternion(quaternions))
    angles = np.linalg.norm(axis_angles, axis=-1)
    axes = axis_angles[angles > HINGE_ANGLE] / angles[angles > HINGE_ANGLE, None]
    principal = np.linalg.svd(axes, full_matrices=False)[2][0]
    return principal * np.sign(principal @ axes.mean(axis=0))


def upright_turn(positions: np.ndarray) -> np.ndarray:
    """(4,) the turn that stands a Human3.6M take's global joint positions (T, 32, 3) up along +Y."""
    feet_to_head = positions[:, 14] - 0.5 * (positions[:, 3] + positions[:, 8])
    stretch = np.linalg.norm(feet_to_head, axis=-1)
    stretched = stretch >= np.quantile(stretch, 1.0 - STRETCHED_OUT_SHARE)
    up = (feet_to_head[stretched] / stretch[stretched, None]).mean(axis=0)
    path = positions[:, 0] - positions[:, 0].mean(axis=0)
    _, spreads, axes = np.linalg.svd(path, full_matrices=False)
    spreads = spreads / np.sqrt(len(path))
    if spreads[1] > TRAVEL_TO_TELL_UP and spreads[2] < FLAT_PATH * spreads[1]:
        up = axes[2] * np.sign(axes[2] @ up)
    up = up / np.linalg.norm(up)
    axis = np.cross(up, [0.0, 1.0, 0.0])
    angle = np.arctan2(np.linalg.norm(axis), up[1])
    return rotations.axis_angle_to_quaternion(axis / max(np.linalg.norm(axis), 1e-12) * angle)


def carry_onto(onto: H36MOnto, motion: Motion, frame_time: float) -> tuple[np.ndarray, np.ndarray]:
    """A Human3.6M take -> the target's root positions (T', 3) and local rotations (T', J, 4), stood up,
    on the floor and resampled to ``frame_time``."""
    _, positions = forward_kinematics_quaternion(motion.local_quaternions, motion.root_positions, motion.skeleton)
    turn = upright_turn(positions)
    local = motion.local_quaternions.copy()
    local[:, 0] = rotations.quaternion_multiply(turn, local[:, 0])
    # a bone's pose is its rotation from the rest pose (the rig's rest is the identity root at the origin)
    bone_rotations = rotations.quaternion_multiply(rotations.quaternion_invert(onto.rest_local), local)
    bone_locations = np.zeros(local.shape[:-1] + (3,))
    bone_locations[:, 0] = rotations.quaternion_apply(turn, motion.root_positions)
    roots, quaternions = retarget.rig_to_model(onto.retarget, bone_rotations, bone_locations)
    roots, quaternions = resampled(roots, quaternions, frame_time / motion.frame_time)
    _, target_positions = forward_kinematics_quaternion(quaternions, roots, onto.retarget.skeleton)
    lowest = np.percentile(target_positions[..., 1].min(axis=-1), FLOOR_PERCENTILE)
    roots[:, 1] += onto.floor_height - lowest
    return roots, rotations.remove_quaternion_sign_flips(rotations.standardize_quaternion(quaternions))


def resampled(roots: np.ndarray, quaternions: np.ndarray, frames_per_frame: float):
    """A take at another rate: ``frames_per_frame`` of its frames per new frame (50 Hz -> 30: 5 / 3)."""
    time = np.arange(0.0, len(roots) - 1 + 1e-9, frames_per_frame)
    before = np.minimum(np.floor(time).astype(np.int64), len(roots) - 1)
    after = np.minimum(before + 1, len(roots) - 1)
    weight = time - before
    new_roots = roots[before] + weight[:, None] * (roots[after] - roots[before])
    new_quaternions = rotations.quaternion_slerp(quaternions[before], quaternions[after], weight[:, None])
    return new_roots, new_quaternions


def floor_height(skeleton: Skeleton, roots: np.ndarray, quaternions: np.ndarray, samples: int = 5000) -> float:
    """The height of a motion's lowest joint on all but FLOOR_PERCENTILE % of (a sample of) its frames."""
    frames = np.random.default_rng(0).choice(len(roots), min(samples, len(roots)), replace=False)
    _, positions = forward_kinematics_quaternion(quaternions[frames], roots[frames], skeleton)
    return float(np.percentile(positions[..., 1].min(axis=-1), FLOOR_PERCENTILE))


def take_name(path: Path) -> str:
    """A take's name in a pack: ``h36m_<subject>_<action>_<subaction>`` (:data:`windows` reads its split)."""
    return f"h36m_{path.parent.name}_{path.stem}"


def write_h36m_pack(h36m_dir, target_data, path, split: str = "train", progress: bool = True) -> Path:
    """One split of Human3.6M (test: subject S5) on the skeleton and at the frame rate of ``target_data``
    (a BVH folder or clip pack of Bandai-Namco), as a clip pack that trains like that data."""
    target = windows.load_clips(target_data, "train", progress=progress)
    h36m_dir = Path(h36m_dir)
    onto = h36m_onto(
        target.skeleton,
        h36m.h36m_sequence_to_motion(h36m.read_h36m_sequence(h36m_dir / REST_POSE_TAKE)),
        floor_height(target.skeleton, target.root_positions, target.local_quaternions),
        target.local_quaternions[:: max(1, len(target.local_quaternions) // MEAN_POSE_FRAMES)],
    )
    takes = sorted(h36m_dir.glob("S*/*.txt"))
    takes = [take for take in takes if (take.parent.name == TEST_SUBJECT) == (split == "test")]
    if not takes:
        raise ValueError(f"{h36m_dir}: no Human3.6M takes (S<k>/<action>_<n>.txt) in the {split} split")
    root_positions, local_quaternions = [], []
    for take in tqdm(takes, desc="carrying Human3.6M", unit="take", disable=not progress):
        roots, quaternions = carry_onto(
            onto, h36m.h36m_sequence_to_motion(h36m.read_h36m_sequence(take)), target.frame_time
        )
        root_positions.append(roots)
        local_quaternions.append(quaternions)
    clips = windows.Clips(
        skeleton=target.skeleton,
        files=tuple(take_name(take) for take in takes),
        lengths=np.array([len(roots) for roots in root_positions], dtype=np.int64),
        root_positions=np.concatenate(root_positions),
        local_quaternions=np.concatenate(local_quaternions),
        frame_time=target.frame_time,
    )
    return windows.write_clips(clips, path)
