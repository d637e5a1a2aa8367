"""Training windows made to look like motion the data lacks: mirror images, slower takes, in-place cycles."""

import numpy as np
import pytest
import torch

from motionmae_core.data import augmentation
from motionmae_core.model import kinematics_torch
from motionmae_core.motion import bvh, retarget, rotations
from motionmae_core.motion.skeleton import forward_kinematics_quaternion


@pytest.fixture(scope="module")
def bandai_clip(bandai_dir):
    motion = bvh.read_bvh(bandai_dir / "dataset-2_walk_normal_001.bvh")
    quaternions = rotations.remove_quaternion_sign_flips(motion.local_quaternions[:65])
    return motion.skeleton, motion.root_positions[:65], quaternions


@pytest.mark.real_data
def test_the_bandai_namco_mirror_image_is_the_reflection_of_the_motion(bandai_clip):
    """Bandai-Namco-2's sides have differently turned bone frames: the turns read off its natural pose
    make the mirrored motion's joints the reflection of their partners', and mirroring twice is the motion."""
    skeleton, root, quaternions = bandai_clip
    symmetry = augmentation.mirror_symmetry(skeleton, retarget.natural_pose(skeleton))
    names = skeleton.names
    assert names[symmetry.partners[names.index("Hand_L")]] == "Hand_R" and symmetry.axis == 0
    mirror_root, mirror_quaternions = kinematics_torch.mirror_motion(
        torch.as_tensor(root), torch.as_tensor(quaternions), symmetry
    )
    _, positions = forward_kinematics_quaternion(quaternions, root, skeleton)
    _, mirrored = forward_kinematics_quaternion(mirror_quaternions.numpy(), mirror_root.numpy(), skeleton)
    reflected = positions[:, symmetry.partners] * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(mirrored, reflected, atol=1e-2)  # centimetres
    twice_root, twice = kinematics_torch.mirror_motion(mirror_root, mirror_quaternions, symmetry)
    np.testing.assert_allclose(twice_root.numpy(), root)
    np.testing.assert_allclose(np.abs((twice.numpy() * quaternions).sum(-1)), 1.0, atol=1e-9)
    # the mirrored joints keep their own frame conventions: a left hand looks like a left hand
    angle = 2 * np.arccos(np.clip(np.abs((mirror_quaternions.numpy() * quaternions).sum(-1)), 0, 1))
    assert np.degrees(angle.mean(axis=0)).max() < 90.0


def test_slowed_down_windows_play_the_start_of_the_window_at_that_speed():
    rng = np.random.default_rng(3)
    root = torch.as_tensor(np.cumsum(rng.normal(size=(2, 9, 3)), axis=1))
    quaternions = torch.as_tensor(rotations.normalize_quaternion(rng.normal(size=(2, 9, 4, 4)) * 0.1 + [1, 0, 0, 0]))
    same_root, same = augmentation.slowed_down(root, quaternions, torch.tensor([1.0, 1.0], dtype=root.dtype))
    torch.testing.assert_close(same_root, root)
    torch.testing.assert_close(same, quaternions)
    half_root, half = augmentation.slowed_down(root, quaternions, torch.tensor([0.5, 0.5], dtype=root.dtype))
    torch.testing.assert_close(half_root[:, ::2], root[:, :5])
    torch.testing.assert_close(half_root[:, 1], (root[:, 0] + root[:, 1]) / 2)
    torch.testing.assert_close(half[:, ::2], quaternions[:, :5])


def test_in_place_takes_out_the_travel_and_keeps_height_and_sway():
    frames = torch.arange(11, dtype=torch.float64)
    sway = torch.sin(frames)
    root = torch.stack([5.0 * frames + sway, 90.0 + sway, -2.0 * frames], dim=-1)[None]
    placed = augmentation.in_place(root)
    torch.testing.assert_close(placed[0, :, 1], root[0, :, 1])
    torch.testing.assert_close(placed[0, -1, [0, 2]], placed[0, 0, [0, 2]])
    torch.testing.assert_close(placed[0, :, 0] - placed[0, 0, 0], sway - sway[0] - frames / 10 * (sway[-1] - sway[0]))


def test_augment_batch_leaves_a_batch_alone_without_augmentation():
    rng = np.random.default_rng(0)
    root = torch.as_tensor(rng.normal(size=(4, 6, 3)))
    quaternions = torch.as_tensor(rotations.normalize_quaternion(rng.normal(size=(4, 6, 3, 4))))
    generator = torch.Generator().manual_seed(0)
    same_root, same = augmentation.augment_batch(root, quaternions, augmentation.NO_AUGMENTATION, None, generator)
    torch.testing.assert_close(same_root, root)
    torch.testing.assert_close(same, quaternions)


@pytest.mark.real_data
def test_retwisted_limbs_hold_the_same_motion_in_other_twists(bandai_clip):
    """Every joint with one child turned about the line to that child, the child turned back: each joint of
    the walk lands where it did (another rig's twist conventions hold the same motion), the rotations differ
    by up to the largest twist, and the root, the branching chest and the end joints keep theirs."""
    skeleton, root, quaternions = bandai_clip
    axes = augmentation.twist_axes(skeleton)
    names = skeleton.names
    turnable = {name for name, axis in zip(names, axes, strict=True) if np.any(axis)}
    assert {"UpperArm_L", "LowerArm_L", "UpperLeg_R", "LowerLeg_R", "Spine"} <= turnable
    assert not turnable & {"Hips", "Chest", "Hand_L", "Toes_R", "Head"}
    settings = augmentation.Augmentation(mirror=0.0, slow_down=0.0, in_place=0.0, retwist=1.0)
    generator = torch.Generator().manual_seed(0)
    batch = torch.as_tensor(root)[None].repeat(3, 1, 1), torch.as_tensor(quaternions)[None].repeat(3, 1, 1, 1)
    twisted_root, twisted = augmentation.augment_batch(*batch, settings, None, generator, skeleton)
    torch.testing.assert_close(twisted_root, batch[0])
    _, positions = forward_kinematics_quaternion(quaternions, root, skeleton)
    for window in twisted.numpy():
        _, moved = forward_kinematics_quaternion(window, root, skeleton)
        np.testing.assert_allclose(moved, positions, atol=1e-6)  # centimetres
    turned = 2 * np.degrees(np.arccos(np.clip(np.abs((twisted.numpy() * quaternions).sum(-1)), 0.0, 1.0)))
    assert 5.0 < turned.max() <= 2 * settings.largest_twist_degrees + 1e-6  # its own twist and its parent's
    assert turned[..., names.index("Hips")].max() < 1e-6
    assert turned[..., [names.index("Hand_L"), names.index("Chest")]].max() > 1.0  # turned back from the parent's
