"""Forward and inverse kinematics: round trips, and numpy and torch agreeing."""

import numpy as np
import pytest
import torch

from motionmae_core.data import h36m_windows
from motionmae_core.model import kinematics_torch, rotations_torch
from motionmae_core.motion import rotations
from motionmae_core.motion import skeleton as kinematics
from motionmae_core.motion.skeleton import Skeleton


@pytest.fixture
def chain():
    rng = np.random.default_rng(3)
    skeleton = Skeleton(
        names=("Hips", "Spine", "Head", "Arm_L", "Hand_L", "Leg_R"),
        parents=[-1, 0, 1, 1, 3, 0],
        offsets=rng.normal(size=(6, 3)) * 10,
    )
    local_quaternions = rotations.normalize_quaternion(rng.normal(size=(7, 6, 4)))
    root_positions = rng.normal(size=(7, 3)) * 50
    return skeleton, local_quaternions, root_positions


def test_forward_kinematics_follows_the_chain(chain):
    skeleton, local_quaternions, root_positions = chain
    local = rotations.quaternion_to_matrix(local_quaternions)
    global_rotations, global_positions = kinematics.forward_kinematics(local, root_positions, skeleton)
    # Arm_L hangs off Spine: root + R_hips o_spine + R_hips R_spine o_arm
    expected_arm = (
        root_positions + (local[:, 0] @ skeleton.offsets[1]) + (local[:, 0] @ local[:, 1] @ skeleton.offsets[3])
    )
    np.testing.assert_allclose(global_positions[:, 3], expected_arm, atol=1e-9)
    np.testing.assert_allclose(
        global_rotations[:, 4], local[:, 0] @ local[:, 1] @ local[:, 3] @ local[:, 4], atol=1e-12
    )
    np.testing.assert_allclose(global_positions[:, 0], root_positions)


def test_inverse_kinematics_recovers_local_rotations(chain):
    skeleton, local_quaternions, root_positions = chain
    local = rotations.quaternion_to_matrix(local_quaternions)
    global_rotations, _ = kinematics.forward_kinematics(local, root_positions, skeleton)
    np.testing.assert_allclose(kinematics.global_to_local_rotations(global_rotations, skeleton), local, atol=1e-9)
    global_quaternions, _ = kinematics.forward_kinematics_quaternion(local_quaternions, root_positions, skeleton)
    recovered = kinematics.global_to_local_quaternions(global_quaternions, skeleton)
    np.testing.assert_allclose(np.abs((recovered * local_quaternions).sum(-1)), 1.0, atol=1e-9)


def test_numpy_and_torch_kinematics_agree(chain):
    skeleton, local_quaternions, root_positions = chain
    local = rotations.quaternion_to_matrix(local_quaternions)
    rotations_np, positions_np = kinematics.forward_kinematics(local, root_positions, skeleton)
    rotations_t, positions_t = kinematics_torch.forward_kinematics(
        torch.as_tensor(local), torch.as_tensor(root_positions), skeleton.parents, skeleton.offsets
    )
    np.testing.assert_allclose(rotations_t.numpy(), rotations_np, atol=1e-5)
    np.testing.assert_allclose(positions_t.numpy(), positions_np, atol=1e-5)

    quaternions_np, positions_q = kinematics.forward_kinematics_quaternion(local_quaternions, root_positions, skeleton)
    quaternions_t, positions_qt = kinematics_torch.forward_kinematics_quaternion(
        torch.as_tensor(local_quaternions), torch.as_tensor(root_positions), skeleton
    )
    np.testing.assert_allclose(quaternions_t.numpy(), quaternions_np, atol=1e-5)  # signs too
    np.testing.assert_allclose(positions_qt.numpy(), positions_q, atol=1e-5)

    local_back = kinematics_torch.global_to_local_rotations(rotations_t, skeleton.parents)
    np.testing.assert_allclose(
        local_back.numpy(), kinematics.global_to_local_rotations(rotations_np, skeleton), atol=1e-5
    )
    quaternions_back = kinematics_torch.global_to_local_quaternions(quaternions_t, skeleton)
    expected = kinematics.global_to_local_quaternions(quaternions_np, skeleton)
    np.testing.assert_allclose(np.abs((quaternions_back.numpy() * expected).sum(-1)), 1.0, atol=1e-5)


def test_torch_forward_kinematics_is_differentiable(chain):
    skeleton, local_quaternions, root_positions = chain
    local = torch.as_tensor(
        rotations.quaternion_to_rotation_6d(local_quaternions), dtype=torch.float32
    ).requires_grad_()
    from motionmae_core.model import rotations_torch

    _, positions = kinematics_torch.forward_kinematics(
        rotations_torch.rotation_6d_to_matrix(local),
        torch.as_tensor(root_positions, dtype=torch.float32),
        skeleton.parents,
        skeleton.offsets,
    )
    positions[:, 4].sum().backward()
    assert torch.isfinite(local.grad).all() and local.grad[:, [0, 1, 3]].abs().sum() > 0
    assert local.grad[:, [2, 4, 5]].abs().sum() == 0  # the hand's position depends on its ancestors only


def test_mirror_symmetry_of_the_human36m_and_bandai_namco_skeletons(bandai_dir):
    from motionmae_core.motion import bvh

    symmetry = h36m_windows.prediction_skeleton().mirror_symmetry()
    names = h36m_windows.prediction_skeleton().names
    assert symmetry is not None and symmetry.axis == 0
    assert names[symmetry.partners[names.index("LeftHand")]] == "RightHand"
    assert names[symmetry.partners[names.index("Spine")]] == "Spine"
    # Bandai-Namco-2 names its sides but turns its right bones' frames against the left ones'
    bandai = bvh.read_bvh(next(bandai_dir.glob("*.bvh"))).skeleton
    assert "Hand_L" in bandai.names and bandai.mirror_symmetry() is None


def test_the_mirrored_motion_is_the_reflection_of_the_motion():
    rng = np.random.default_rng(7)
    arm = rng.normal(size=3) * 10
    mirrored_arm = arm * [-1.0, 1.0, 1.0]
    skeleton = Skeleton(
        names=("Hips", "Spine", "LeftArm", "LeftHand", "RightArm", "RightHand"),
        parents=[-1, 0, 1, 2, 1, 4],
        offsets=[[0, 0, 0], [0, 10, 0], arm, [0, 20, 0], mirrored_arm, [0, 20, 0]],
    )
    symmetry = skeleton.mirror_symmetry()
    assert symmetry is not None and symmetry.axis == 0 and list(symmetry.partners) == [0, 1, 4, 5, 2, 3]
    quaternions = torch.as_tensor(rotations.normalize_quaternion(rng.normal(size=(5, 6, 4))))
    root = torch.as_tensor(rng.normal(size=(5, 3)) * 50)
    mirror_root, mirror_quaternions = kinematics_torch.mirror_motion(root, quaternions, symmetry)
    offsets = torch.as_tensor(skeleton.offsets)
    _, positions = kinematics_torch.forward_kinematics(
        rotations_torch.quaternion_to_matrix(quaternions), root, skeleton.parents, offsets
    )
    _, mirror_positions = kinematics_torch.forward_kinematics(
        rotations_torch.quaternion_to_matrix(mirror_quaternions), mirror_root, skeleton.parents, offsets
    )
    reflected = positions[:, symmetry.partners] * torch.tensor([-1.0, 1.0, 1.0], dtype=positions.dtype)
    torch.testing.assert_close(mirror_positions, reflected)
    # twice is the motion itself
    twice = kinematics_torch.mirror_motion(mirror_root, mirror_quaternions, symmetry)
    torch.testing.assert_close(twice[0], root)
    torch.testing.assert_close(twice[1], quaternions)
