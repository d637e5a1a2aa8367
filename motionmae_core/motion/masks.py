"""Which frames of an animator's take are known and which get new keys, as (frames, joints) masks.

The add-on reads the keys of an armature into ``keyed`` (T, J): a key on the
joint's bone on that frame. These rules turn it, and the animator's choices
in the panel, into what the engine keeps and what is written back; they hold
no Blender data, so they are tested without Blender.
"""

from __future__ import annotations

import numpy as np


def known_frames(keyed: np.ndarray, animated: np.ndarray) -> np.ndarray:
    """(T, J) what the engine keeps: the keyed frames, and every frame of a joint whose bone has no keys at
    all (``animated`` (J,) False: it holds its pose throughout, or a joint without a bone its reference)."""
    return np.asarray(keyed, dtype=bool) | ~np.asarray(animated, dtype=bool)


def between_keys(keyed: np.ndarray) -> np.ndarray:
    """(T, J) the frames strictly between a joint's first and last key that hold no key."""
    count = np.cumsum(keyed, axis=0)
    return ~keyed & (count > 0) & (count < count[-1])


def every_nth_after_key(keyed: np.ndarray, step: int) -> np.ndarray:
    """(T, J) the frames a whole number of ``step`` frames after the joint's latest key (all with step 1)."""
    frame = np.arange(len(keyed))[:, None]
    previous_key = np.maximum.accumulate(np.where(keyed, frame, -1), axis=0)
    return (frame - previous_key) % step == 0


def gap_frames_to_write(keyed, in_scope, writable_joints, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Fill Gaps: (the gaps (T, J) within ``in_scope`` (T,) frames and ``writable_joints`` (J,), the frames
    (T, J) of them that get keys, every ``step``-th after a key)."""
    gaps = between_keys(keyed) & np.asarray(in_scope)[:, None] & np.asarray(writable_joints)[None, :]
    return gaps, gaps & every_nth_after_key(keyed, step)


def continuation_frames_to_write(num_frames: int, predicted: int, writable_joints, step: int) -> np.ndarray:
    """Predict Continuation: (T, J) every ``step``-th of the last ``predicted`` of ``num_frames`` frames,
    counted from the last key before them, on ``writable_joints`` (J,)."""
    frame = np.arange(num_frames)
    after_last_key = frame >= num_frames - predicted
    on_step = (frame - (num_frames - predicted - 1)) % step == 0
    return (after_last_key & on_step)[:, None] & np.asarray(writable_joints)[None, :]


def count_runs(rows: np.ndarray) -> int:
    """How many runs of consecutive True values ``rows`` (T,) holds: the gaps a report counts."""
    rows = np.asarray(rows, dtype=bool)
    return int(np.count_nonzero(rows[1:] & ~rows[:-1]) + rows[0]) if len(rows) else 0
