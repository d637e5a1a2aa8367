"""The in-betweening metrics of Harvey et al. 2020 (docs/benchmark.md section 1).

All three take batched windows with time on axis 1: ``(N, T, J, C)``, the
predicted frames and the ground truth of the same frames. Global
quaternions are compared as they come out of forward kinematics by
quaternion products, without standardising their sign, exactly as the
LAFAN1 benchmark code does.
"""

from __future__ import annotations

import numpy as np


def l2q(predicted_quaternions: np.ndarray, true_quaternions: np.ndarray) -> float:
    """Global quaternions (N, T, J, 4): per frame the L2 norm of the difference
    over all J*4 values, averaged over frames and windows."""
    difference = np.asarray(predicted_quaternions) - np.asarray(true_quaternions)
    return float(np.sqrt(np.square(difference).sum(axis=(-2, -1))).mean())


def l2p(predicted_positions: np.ndarray, true_positions: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """Global positions (N, T, J, 3), each normalised by the training ``mean``
    and ``std`` (J, 3); per frame the L2 norm over the J*3 values, averaged over
    frames and windows."""
    predicted = (np.asarray(predicted_positions) - mean) / std
    true = (np.asarray(true_positions) - mean) / std
    return float(np.sqrt(np.square(predicted - true).sum(axis=(-2, -1))).mean())


def npss(predicted: np.ndarray, true: np.ndarray) -> float:
    """Normalised power spectrum similarity (Gopalakrishnan et al. 2019), as the
    LAFAN1 benchmark computes it on global quaternions.

    Windows (N, T, ...) are flattened to (N, T, D) channels. Per channel: the
    squared real part of the FFT along time, normalised to sum 1, summed
    cumulatively over frequency; the L1 distance between the predicted and
    the true cumulative spectra is averaged over all windows and channels
    with the true channel's total power as weight.
    """
    predicted = np.asarray(predicted)
    true = np.asarray(true)
    predicted = predicted.reshape(predicted.shape[:2] + (-1,))
    true = true.reshape(true.shape[:2] + (-1,))
    predicted_power = np.square(np.real(np.fft.fft(predicted, axis=1)))
    true_power = np.square(np.real(np.fft.fft(true, axis=1)))
    predicted_total = predicted_power.sum(axis=1, keepdims=True)
    true_total = true_power.sum(axis=1, keepdims=True)
    # a channel that is zero at every frame has no spectrum; its weight is zero anyway
    predicted_cumulative = np.cumsum(_safe_divide(predicted_power, predicted_total), axis=1)
    true_cumulative = np.cumsum(_safe_divide(true_power, true_total), axis=1)
    distance = np.abs(predicted_cumulative - true_cumulative).sum(axis=1)
    return float(np.average(distance, weights=true_total[:, 0]))


def _safe_divide(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)
