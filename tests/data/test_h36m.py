"""Human3.6M exponential-map files: skeleton facts, loading, 25 Hz down-sampling, missing files, FK."""

import json
from pathlib import Path

import numpy as np
import pytest

from motionmae_core.data import h36m

SKELETON_JSON = Path(__file__).resolve().parents[3] / "shared" / "data" / "h3.6m" / "skeleton.json"


def test_skeleton_matches_skeleton_json():
    if not SKELETON_JSON.exists():
        pytest.skip(f"{SKELETON_JSON} absent")
    facts = json.loads(SKELETON_JSON.read_text())
    skeleton = h36m.h36m_skeleton()
    assert skeleton.num_joints == 32 and len(set(skeleton.names)) == 32
    assert skeleton.parents.tolist() == facts["parents"]
    np.testing.assert_array_equal(skeleton.offsets, facts["offsets"])
    assert facts["units"] == "millimetres" and facts["frame_rate_hz"] == h36m.FRAME_RATE_HZ
    assert facts["columns_per_frame"] == h36m.VALUES_PER_FRAME
    # "dropping joints 0, 1, 6, 11, 16, 20, 23, 24, 28, 31" (Mao et al. 2020)
    assert len(h36m.MPJPE_JOINTS) == 22
    assert set(range(32)) - set(h36m.MPJPE_JOINTS) == {0, 1, 6, 11, 16, 20, 23, 24, 28, 31}


def expmap2rotmat(r, eps):
    """Rodrigues' formula as Martinez et al. write it (they use eps = float32 epsilon)."""
    theta = np.linalg.norm(r)
    axis = r / (theta + eps) if theta + eps > 0 else r
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * cross + (1 - np.cos(theta)) * cross @ cross


def revert_coordinate_space(channels, eps):
    """Martinez et al.: integrate the root's per-frame deltas from R0 = I, T0 = 0 (row vectors)."""
    channels = channels.copy()
    previous_rotation, previous_position = np.eye(3), np.zeros(3)
    rotations_out = []
    for frame in channels:
        rotation = expmap2rotmat(frame[3:6], eps) @ previous_rotation
        position = previous_position + previous_rotation.T @ frame[:3]
        frame[:3] = position
        rotations_out.append(rotation)
        previous_rotation, previous_position = rotation, position
    return channels, rotations_out


def martinez_fkl(frame, root_rotation, eps):
    """xyz_j = offset_j @ R_parent + xyz_parent, R_j = R_local_j @ R_parent (row vectors), root as given."""
    parents, offsets = h36m.PARENTS, np.array(h36m.OFFSETS_MM)
    positions, global_rotations = [], []
    for joint in range(32):
        local = expmap2rotmat(frame[3 + 3 * joint : 6 + 3 * joint], eps)
        if parents[joint] == -1:
            global_rotations.append(local if root_rotation is None else root_rotation)
            positions.append(offsets[joint] + frame[:3])
        else:
            parent = parents[joint]
            positions.append(offsets[joint] @ global_rotations[parent] + positions[parent])
            global_rotations.append(local @ global_rotations[parent])
    return np.array(positions)


@pytest.fixture(scope="module")
def walking(h36m_dir):
    return h36m.read_h36m_sequence(h36m_dir / "S1" / "walking_1.txt")


@pytest.mark.real_data
def test_read_sequence(walking, h36m_dir):
    num_lines = len((h36m_dir / "S1" / "walking_1.txt").read_text().splitlines())
    assert walking.shape == (num_lines, 99) and walking.dtype == np.float64
    motion = h36m.h36m_sequence_to_motion(walking, name="S1/walking_1")
    assert motion.local_quaternions.shape == (num_lines, 32, 4) and motion.frame_time == 0.02
    np.testing.assert_allclose(np.linalg.norm(motion.local_quaternions, axis=-1), 1.0, atol=1e-12)


@pytest.mark.real_data
def test_fk_matches_martinez_with_root_removed(walking):
    """Mao et al.'s protocol zeroes the root columns; the published formula, eps and all."""
    sequence = walking[::100].copy()
    sequence[:, :6] = 0.0
    positions = h36m.h36m_sequence_to_motion(sequence).global_positions()
    eps = np.finfo(np.float32).eps
    expected = np.array([martinez_fkl(frame, None, eps) for frame in sequence])
    np.testing.assert_allclose(positions, expected, atol=1e-3)


@pytest.mark.real_data
def test_fk_matches_martinez_with_integrated_root(walking):
    # without Martinez's eps: it shortens every root delta by ~1e-7 rad, which adds up to ~0.3 mm over this clip
    reverted, root_rotations = revert_coordinate_space(walking, eps=0.0)
    positions = h36m.h36m_sequence_to_motion(walking).global_positions()
    for frame in range(0, len(walking), 97):
        expected = martinez_fkl(reverted[frame], root_rotations[frame], eps=0.0)
        np.testing.assert_allclose(positions[frame], expected, atol=1e-6, err_msg=f"frame {frame}")


@pytest.mark.real_data
def test_root_columns_are_per_frame_deltas(walking):
    """The raw root columns stay within a few centimetres while the integrated walk covers metres."""
    assert np.abs(walking[:, :3]).max() < 50.0
    motion = h36m.h36m_sequence_to_motion(walking)
    assert np.ptp(motion.root_positions, axis=0).max() > 1500.0
    # the root stays at walking height: little motion along the body's mean up direction
    up = (motion.global_positions()[:, h36m.JOINT_NAMES.index("Head")] - motion.root_positions).mean(0)
    up /= np.linalg.norm(up)
    assert np.std(motion.root_positions @ up) < 50.0


def write_sequence(path: Path, num_frames: int, values_per_frame: int = 99):
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = np.random.default_rng(0).normal(scale=0.1, size=(num_frames, values_per_frame))
    np.savetxt(path, rows, delimiter=",", fmt="%.7f")


def test_broken_file_names_the_file(tmp_path):
    path = tmp_path / "S1" / "walking_1.txt"
    write_sequence(path, 3, values_per_frame=98)
    with pytest.raises(ValueError, match=f"{path}: expected 99 values per line, found 98"):
        h36m.read_h36m_sequence(path)
