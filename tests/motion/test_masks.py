"""The rules for what an animator's take keeps and what gets keys (motionmae_core.motion.masks), without Blender."""

import numpy as np

from motionmae_core.motion import masks

# frames 0..11 of two joints: joint 0 keyed on 2, 6 and 10; joint 1 on 0 and 4
KEYED = np.zeros((12, 2), dtype=bool)
KEYED[[2, 6, 10], 0] = True
KEYED[[0, 4], 1] = True


def test_the_gaps_are_the_frames_between_a_joints_first_and_last_key():
    gaps = masks.between_keys(KEYED)
    np.testing.assert_array_equal(np.flatnonzero(gaps[:, 0]), [3, 4, 5, 7, 8, 9])
    np.testing.assert_array_equal(np.flatnonzero(gaps[:, 1]), [1, 2, 3])


def test_every_nth_frame_counts_from_the_latest_key():
    rows = masks.every_nth_after_key(KEYED, 2)
    np.testing.assert_array_equal(np.flatnonzero(rows[:, 0]), [1, 2, 4, 6, 8, 10])  # frame 1: no gap, never written
    np.testing.assert_array_equal(np.flatnonzero(rows[:, 1]), [0, 2, 4, 6, 8, 10])
    assert masks.every_nth_after_key(KEYED, 1).all()


def test_a_bone_without_keys_is_known_throughout():
    known = masks.known_frames(KEYED, animated=np.array([True, False]))
    np.testing.assert_array_equal(known[:, 0], KEYED[:, 0])
    assert known[:, 1].all()


def test_fill_gaps_writes_within_the_scope_and_the_writable_joints_only():
    in_scope = np.arange(12) <= 8
    gaps, write = masks.gap_frames_to_write(KEYED, in_scope, np.array([True, False]), step=2)
    np.testing.assert_array_equal(np.flatnonzero(gaps[:, 0]), [3, 4, 5, 7, 8])
    assert not gaps[:, 1].any()
    np.testing.assert_array_equal(np.flatnonzero(write[:, 0]), [4, 8])
    assert masks.count_runs(gaps.any(axis=1)) == 2


def test_a_continuation_writes_every_nth_frame_after_the_last_key():
    write = masks.continuation_frames_to_write(12, 5, np.array([True, True]), step=2)  # frames 7..11 predicted
    np.testing.assert_array_equal(np.flatnonzero(write[:, 0]), [8, 10])
    np.testing.assert_array_equal(write[:, 0], write[:, 1])


def test_runs_are_counted_wherever_they_lie():
    assert masks.count_runs(np.array([True, True, False, True, False, False, True])) == 3
    assert masks.count_runs(np.zeros(0, dtype=bool)) == 0
