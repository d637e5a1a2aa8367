"""L2Q, L2P and NPSS on cases small enough to work out by hand."""

import numpy as np
import pytest

from motionmae_core.evaluation.metrics import l2p, l2q, npss
from motionmae_core.motion import rotations


@pytest.fixture
def quaternions():
    rng = np.random.default_rng(1)
    return rotations.normalize_quaternion(rng.normal(size=(3, 7, 5, 4)))


def test_identical_motion_scores_zero(quaternions):
    positions = np.random.default_rng(2).normal(size=(3, 7, 5, 3))
    assert l2q(quaternions, quaternions) == 0.0
    assert l2p(positions, positions, np.zeros((5, 3)), np.ones((5, 3))) == 0.0
    assert npss(quaternions, quaternions) == pytest.approx(0.0, abs=1e-12)


def test_l2q_is_the_norm_over_joints_and_components_per_frame(quaternions):
    # the same offset of 0.1 on all 5 * 4 values of every frame: sqrt(20 * 0.01) per frame
    assert l2q(quaternions + 0.1, quaternions) == pytest.approx(np.sqrt(0.2))


def test_l2q_averages_frame_norms_not_squares():
    true = np.zeros((1, 2, 1, 4))
    predicted = true.copy()
    predicted[0, 0, 0, :2] = [3.0, 4.0]  # frame 0 is off by 5, frame 1 is exact
    assert l2q(predicted, true) == pytest.approx(2.5)


def test_l2p_normalises_by_the_statistics_and_ignores_the_mean():
    true = np.zeros((2, 3, 2, 3))
    predicted = true.copy()
    predicted[..., 1, 0] = 2.0  # joint 1 off by 2 along x, where the std is 4
    std = np.ones((2, 3))
    std[1, 0] = 4.0
    mean = np.full((2, 3), 7.0)
    assert l2p(predicted, true, mean, std) == pytest.approx(0.5)


def test_npss_by_hand():
    # true [1, 1]: real FFT [2, 0], normalised power [1, 0], cumulative [1, 1];
    # predicted [1, -1]: real FFT [0, 2], cumulative [0, 1]; L1 distance 1
    true = np.array([1.0, 1.0]).reshape(1, 2, 1)
    predicted = np.array([1.0, -1.0]).reshape(1, 2, 1)
    assert npss(predicted, true) == pytest.approx(1.0)


def test_npss_weights_channels_by_true_power():
    # channel 0: distance 1 with true power 4; channel 1: distance 0 with true power 16
    true = np.array([[1.0, 2.0], [1.0, -2.0]])[None]
    predicted = np.array([[1.0, 2.0], [-1.0, -2.0]])[None]
    assert npss(predicted, true) == pytest.approx(4.0 / 20.0)


def test_npss_ignores_scale_and_sign_per_channel(quaternions):
    assert npss(-3.0 * quaternions, quaternions) == pytest.approx(0.0, abs=1e-12)


def test_npss_flattens_joints_into_channels(quaternions):
    predicted = quaternions + np.random.default_rng(3).normal(scale=0.1, size=quaternions.shape)
    flat = npss(predicted.reshape(3, 7, 20), quaternions.reshape(3, 7, 20))
    assert npss(predicted, quaternions) == pytest.approx(flat)
    assert flat > 0.0


def test_npss_is_finite_when_a_channel_is_zero_throughout():
    true = np.random.default_rng(4).normal(size=(2, 6, 3))
    true[..., 1] = 0.0
    predicted = true + 0.1
    assert np.isfinite(npss(predicted, true))
