"""Blender's F-curves through keys, in numpy: what an animator's keys give between them.

New keys in Blender are Bezier keys with auto-clamped handles on an F-curve whose auto smoothing is
"Continuous Acceleration" (the defaults). Every channel is a curve of its own. Its handles reach a
third of the way to the neighbouring keys in time, so between two keys the value is a cubic in time.
The first and last keys, and every key that is a peak or a dip of its channel, have flat handles;
between such keys the handles are what makes the acceleration continuous through each key, kept
within the neighbouring keys' values (a handle that would pass one is held there and the rest solved
again). This restates Blender's ``BKE_fcurve_handles_recalc`` for that case; the tests hold it to
Blender's own F-curves.
"""

from __future__ import annotations

import numpy as np

# a locked handle that wants back inside its range is released at most this many times (Blender's bound)
MOST_RELEASES = 2


def bezier_through_keys(values: np.ndarray, keyed: np.ndarray) -> np.ndarray:
    """values (T, C) and keyed (T,) -> Blender's curves through the keyed values, evaluated on every
    frame (T, C): each key's value held before the first key and after the last."""
    values = np.asarray(values, dtype=np.float64)
    frames = np.flatnonzero(keyed)
    if not len(frames):
        raise ValueError("a curve needs at least one key")
    result = np.empty_like(values)
    result[: frames[0]] = values[frames[0]]
    result[frames[-1] :] = values[frames[-1]]
    if len(frames) == 1:
        return result
    keys = values[frames]
    # each key's right handle, as a rise in value over the third of the way to the next key
    rises = _handle_rises(frames, keys)
    spans = np.diff(frames)
    ratio = np.ones(len(frames))
    ratio[1:-1] = spans[1:] / spans[:-1]
    at = np.arange(frames[0], frames[-1])
    segment = np.searchsorted(frames, at, side="right") - 1
    t = ((at - frames[segment]) / spans[segment])[:, None]
    start, end = keys[segment], keys[segment + 1]
    start_handle = start + rises[segment]
    end_handle = end - rises[segment + 1] / ratio[segment + 1, None]
    u = 1.0 - t
    result[at] = u**3 * start + 3 * u * u * t * start_handle + 3 * u * t * t * end_handle + t**3 * end
    return result


def _handle_rises(frames: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Keys at ``frames`` (K,) with ``keys`` (K, C) -> (K, C) the rise of each key's right handle; its left
    handle falls by that over the ratio of the spans after and before the key, so that the slope is one.

    Every channel's keys are one tridiagonal system, in which the keys with flat handles are fixed at
    zero and so split it into the runs Blender solves one by one; all channels are solved together."""
    count, channels = keys.shape
    spans = np.diff(frames).astype(np.float64)
    steps = np.diff(keys, axis=0)  # (K - 1, C)
    ratio = np.ones(count)
    ratio[1:-1] = spans[1:] / spans[:-1]
    flat = np.ones((count, channels), dtype=bool)
    flat[1:-1] = steps[:-1] * steps[1:] <= 0  # a peak or a dip of its channel (or a plateau)

    # the right handle of each key and the left of the next lie between the two keys' values
    lower, upper = np.full((count, channels), -np.inf), np.full((count, channels), np.inf)
    for key, reach in ((np.s_[:-1], steps), (np.s_[1:], steps * ratio[1:, None])):
        upper[key] = np.where(reach > 0, np.minimum(upper[key], reach), 0.0)
        lower[key] = np.where(reach < 0, np.maximum(lower[key], reach), 0.0)

    # continuous acceleration through every free key (Blender's bezier_eq_continuous)
    equations = np.zeros((4, count, channels))  # sub-diagonal, diagonal, super-diagonal, right side
    equations[1] = 1.0
    inner = (slice(1, -1),)
    equations[0][inner] = (ratio[1:-1] ** 2)[:, None]
    equations[1][inner] = (2.0 * (ratio[1:-1] + 1.0))[:, None]
    equations[2][inner] = (1.0 / ratio[2:])[:, None]
    equations[3][inner] = steps[:-1] * (ratio[1:-1] ** 2)[:, None] + steps[1:]
    equations[:, flat] = [[0.0], [1.0], [0.0], [0.0]]
    # the run a free key lies in: keys between the same two flat ones, per channel
    run = np.cumsum(flat, axis=0) * channels + np.arange(channels)

    system = equations.copy()
    held = np.zeros((count, channels), dtype=bool)
    releases = np.zeros((count, channels), dtype=int)
    while True:
        rises = _solve_tridiagonal(*system)
        outside = (rises < lower) | (rises > upper)
        target = np.where(rises > upper, upper, lower)
        # hold the handles that leave their range away from zero, in a run with such ones (Blender's
        # heuristic), else all that leave it
        away = outside & (target != 0.0)
        hold = away | (outside & ~_any_in_run(away, run))
        if hold.any():
            held |= hold
            system[:, hold] = [[0.0], [1.0], [0.0], [0.0]]
            system[3, hold] = target[hold]
        # in a run with nothing to hold, release held handles that want back into their range
        sub, diagonal, sup, right = equations
        residual = sub * _shifted(rises, 1) + diagonal * rises + sup * _shifted(rises, -1) - right
        pull = -residual * diagonal
        release = (
            held
            & ~_any_in_run(hold, run)
            & (releases < MOST_RELEASES)
            & (((pull > 0) & (rises < upper)) | ((pull < 0) & (rises > lower)))
        )
        if not (hold.any() or release.any()):
            return rises
        held &= ~release
        releases += release
        system[:, release] = equations[:, release]


def _any_in_run(flags: np.ndarray, run: np.ndarray) -> np.ndarray:
    """(K, C) whether any key of each key's run has its flag set."""
    return np.bincount(run.ravel(), weights=flags.ravel(), minlength=run.max() + 1)[run] > 0


def _shifted(values: np.ndarray, by: int) -> np.ndarray:
    """values moved ``by`` keys along the first axis, zero where nothing comes in."""
    shifted = np.zeros_like(values)
    if by > 0:
        shifted[by:] = values[:-by]
    else:
        shifted[:by] = values[-by:]
    return shifted


def _solve_tridiagonal(sub, diagonal, sup, right) -> np.ndarray:
    """The Thomas algorithm along the first axis: sub[i] x[i-1] + diagonal[i] x[i] + sup[i] x[i+1] = right[i]."""
    count = len(diagonal)
    factor, value = np.zeros_like(right), np.zeros_like(right)
    factor[0], value[0] = sup[0] / diagonal[0], right[0] / diagonal[0]
    for i in range(1, count):
        pivot = diagonal[i] - sub[i] * factor[i - 1]
        factor[i] = sup[i] / pivot
        value[i] = (right[i] - sub[i] * value[i - 1]) / pivot
    solution = np.zeros_like(right)
    solution[-1] = value[-1]
    for i in range(count - 2, -1, -1):
        solution[i] = value[i] - factor[i] * solution[i + 1]
    return solution
