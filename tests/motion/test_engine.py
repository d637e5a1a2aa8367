"""The engine: one call for every mask pattern, windows blended, keys untouched."""

import numpy as np
import pytest

from motionmae_core.motion import baselines, engine, rotations
from motionmae_core.motion.skeleton import Motion, Skeleton


def make_motion(num_frames=150, seed=0) -> Motion:
    rng = np.random.default_rng(seed)
    skeleton = Skeleton(names=("Hips", "Spine", "Head", "Arm"), parents=[-1, 0, 1, 1], offsets=rng.normal(size=(4, 3)))
    time = np.linspace(0, 3, num_frames)[:, None, None]
    axis_angle = 0.8 * np.sin(time * rng.uniform(1, 3, size=(1, 4, 3)) + rng.uniform(0, 6, size=(1, 4, 3)))
    root = np.stack([np.linspace(0, 300, num_frames), 90 + np.sin(np.arange(num_frames) / 5), np.zeros(num_frames)], -1)
    return Motion(skeleton, root, rotations.axis_angle_to_quaternion(axis_angle), 1 / 30, "synthetic")


class EchoModel:
    """Returns what it is given, so the engine's framing and blending must undo themselves exactly."""

    window_length = 65

    def __init__(self, skeleton):
        self.skeleton = skeleton
        self.calls = 0

    def complete(self, root_positions, local_quaternions, known):
        assert root_positions.shape[1] == self.window_length
        self.calls += 1
        return root_positions.copy(), local_quaternions.copy()


def every_kth_frame(num_frames, num_joints, k):
    known = np.zeros((num_frames, num_joints), dtype=bool)
    known[::k] = True
    known[-1] = True
    return known


def test_interpolation_keeps_keys_bit_identical():
    motion = make_motion()
    known = every_kth_frame(motion.num_frames, 4, 10)
    filled = engine.fill_motion(motion, known, "interpolation")
    assert np.array_equal(filled.local_quaternions[known], motion.local_quaternions[known])
    assert np.array_equal(filled.root_positions[known[:, 0]], motion.root_positions[known[:, 0]])
    assert not np.allclose(filled.local_quaternions[~known], motion.local_quaternions[~known])


def test_model_windows_are_framed_and_blended_consistently():
    motion = make_motion(num_frames=200)
    known = every_kth_frame(motion.num_frames, 4, 10)
    known[50:53, 2] = True  # one bone keyed where others are not
    model = EchoModel(motion.skeleton)
    filled = engine.fill_motion(motion, known, model)
    expected_root, expected_quaternions = baselines.first_guess(motion.root_positions, motion.local_quaternions, known)
    assert model.calls >= 1
    np.testing.assert_allclose(filled.root_positions, expected_root, atol=1e-9)
    np.testing.assert_allclose(np.abs((filled.local_quaternions * expected_quaternions).sum(-1)), 1.0, atol=1e-9)
    assert np.array_equal(filled.local_quaternions[known], motion.local_quaternions[known])


def test_first_guess_continues_the_motion_beyond_the_outermost_keys():
    """A joint turning at a steady rate, a root moving at a steady speed, keys at frames 10, 14, 20, 24:
    beyond the keys the guess goes on at the rate between the two outermost keys, slowing by the decay
    per frame; between the keys it is interpolation (the cubic of a steady motion; the smoothest curve through
    the keys, of quaternion components, is steady to 1e-4 radians in these short gaps); a joint with one key
    holds it."""
    frames, rate = 40, np.array([0.0, 0.05, 0.0])
    quaternions = np.tile(rotations.axis_angle_to_quaternion(rate * np.arange(frames)[:, None])[:, None], (1, 2, 1))
    root = np.stack([3.0 * np.arange(frames), np.full(frames, 90.0), np.zeros(frames)], -1)
    known = np.zeros((frames, 2), dtype=bool)
    known[[10, 14, 20, 24], 0] = True
    known[10, 1] = True
    guess_root, guess_quaternions = baselines.first_guess(root, quaternions, known)

    decay = baselines.EXTRAPOLATION_DECAY
    beyond = np.concatenate([np.arange(10, 0, -1), np.zeros(15), np.arange(1, 16)])
    travelled = decay * (1 - decay**beyond) / (1 - decay)  # frames' worth of the last key's velocity
    sign = np.where(np.arange(frames) < 10, -1.0, 1.0)
    anchor = np.where(np.arange(frames) < 10, 10, 24)
    inside = slice(10, 25)
    expected_angle = np.where(beyond > 0, 0.05 * (anchor + sign * travelled), 0.05 * np.arange(frames))
    angle = rotations.quaternion_to_axis_angle(guess_quaternions[:, 0])[:, 1]
    np.testing.assert_allclose(angle, expected_angle, atol=1e-4)
    np.testing.assert_allclose(angle[beyond > 0], expected_angle[beyond > 0], atol=1e-9)
    np.testing.assert_allclose(guess_root[:, 0], np.where(beyond > 0, 3.0 * (anchor + sign * travelled), root[:, 0]))
    _, interpolated = baselines.interpolate_between_keys(root, quaternions, known)
    np.testing.assert_allclose(guess_quaternions[inside], interpolated[inside], atol=1e-4)
    np.testing.assert_allclose(guess_quaternions[:, 1], np.broadcast_to(quaternions[10, 1], (frames, 4)), atol=1e-12)
    assert travelled.max() < decay / (1 - decay)  # the motion comes to rest


def test_cubic_between_keys_runs_on_through_keys_where_interpolation_turns():
    """A root accelerating along x and a joint speeding up its turn, keyed every 5th frame: the cubic
    keeps the keys, follows the motion closer than LERP / SLERP between them, and is exact for a
    steady motion (there it is the interpolation)."""
    frames = 41
    t = np.arange(frames, dtype=float)
    root = np.stack([0.1 * t**2, np.full(frames, 90.0), np.zeros(frames)], -1)
    turning = rotations.axis_angle_to_quaternion(0.002 * t[:, None] ** 2 * np.array([0.0, 1.0, 0.0]))
    quaternions = np.stack([turning, turning], axis=1)
    known = np.zeros((frames, 2), dtype=bool)
    known[::5] = True

    cubic_root, cubic_quaternions = baselines.cubic_between_keys(root, quaternions, known)
    linear_root, linear_quaternions = baselines.interpolate_between_keys(root, quaternions, known)
    assert np.array_equal(cubic_quaternions[known], quaternions[known])
    assert np.array_equal(cubic_root[known[:, 0]], root[known[:, 0]])
    for cubic, linear, true in ((cubic_root, linear_root, root), (cubic_quaternions, linear_quaternions, quaternions)):
        assert np.abs(cubic - true).max() < 0.7 * np.abs(linear - true).max()

    steady_root = np.stack([3.0 * t, np.full(frames, 90.0), np.zeros(frames)], -1)
    steady = np.tile(
        rotations.axis_angle_to_quaternion(0.05 * t[:, None] * np.array([0.0, 1.0, 0.0]))[:, None], (1, 2, 1)
    )
    cubic_root, cubic_quaternions = baselines.cubic_between_keys(steady_root, steady, known)
    np.testing.assert_allclose(cubic_root, steady_root, atol=1e-9)
    np.testing.assert_allclose(cubic_quaternions, steady, atol=1e-9)


def test_cubic_between_keys_bends_a_long_gap_as_much_as_one_of_bend_frames():
    """A root moving one unit a frame into a key, then still: the cubic overshoots the key's hold by
    at most 0.5 * min(gap, BEND_FRAMES) * 4/27 (Hermite's tangent weight peaks at a third of the gap)."""

    def overshoot(gap):
        frames = gap + 2
        x = np.minimum(np.arange(frames, dtype=float), 1.0)
        root = np.stack([x, np.zeros(frames), np.zeros(frames)], -1)
        known = np.zeros((frames, 1), dtype=bool)
        known[[0, 1, -1]] = True
        cubic_root, _ = baselines.cubic_between_keys(root, np.tile([1.0, 0, 0, 0], (frames, 1, 1)), known)
        return cubic_root[:, 0].max() - 1.0

    full = 0.5 * baselines.BEND_FRAMES * 4 / 27
    assert overshoot(baselines.BEND_FRAMES // 2) == pytest.approx(full / 2)
    assert overshoot(baselines.BEND_FRAMES) == pytest.approx(full)
    assert overshoot(3 * baselines.BEND_FRAMES) == pytest.approx(full)


def test_smoothest_through_keys_makes_the_squared_second_differences_least():
    """Against the definition, solved as least squares: every channel through its own keys, a straight line
    stays straight, a channel with one key comes back as given."""
    rng = np.random.default_rng(3)
    frames, channels = 30, 4
    values = rng.normal(size=(2, frames, channels))
    keyed = rng.random((2, frames, channels)) < 0.3
    keyed[:, [0, -1]] = True
    keyed[1, :, 3] = False
    keyed[1, 12, 3] = True
    smoothest = baselines.smoothest_through_keys(values, keyed)
    second_difference = np.diff(np.eye(frames), 2, axis=0)
    for window in range(2):
        for channel in range(channels):
            keys, curve = keyed[window, :, channel], values[window, :, channel]
            if keys.sum() < 2:
                np.testing.assert_array_equal(smoothest[window, :, channel], curve)
                continue
            free, _, _, _ = np.linalg.lstsq(
                second_difference[:, ~keys], -second_difference[:, keys] @ curve[keys], rcond=None
            )
            np.testing.assert_allclose(smoothest[window, ~keys, channel], free, atol=1e-9)
            np.testing.assert_array_equal(smoothest[window, keys, channel], curve[keys])
    line = np.tile(2.0 + 0.5 * np.arange(frames)[:, None], (1, channels))
    np.testing.assert_allclose(baselines.smoothest_through_keys(line, keyed[0]), line, atol=1e-9)


def test_the_first_guess_is_the_smoothest_curve_in_short_gaps_and_the_cubic_in_long_ones(monkeypatch):
    """A root accelerating and a joint speeding up its turn, keyed every 4th frame up to frame 40 and every
    12th after: in the short gaps the guess moves from the cubic towards the smoothest curve through the keys,
    closer to the motion, by at most a quarter of SMOOTHEST_DEPARTURE of the gap's key step, and trusted
    without bound it is that curve; in the long gaps it is the cubic; with a model rate a quarter of the take's,
    all gaps are short."""
    frames = 77
    t = np.arange(frames, dtype=float)
    root = np.stack([0.1 * t**2 + 5 * np.sin(t / 6), np.full(frames, 90.0), np.zeros(frames)], -1)
    quaternions = np.tile(
        rotations.axis_angle_to_quaternion(0.0004 * t[:, None] ** 2 * np.array([0.0, 1.0, 0.0]))[:, None], (1, 2, 1)
    )
    known = np.zeros((frames, 2), dtype=bool)
    known[0:41:4] = True
    known[40::12] = True
    short, long = np.arange(frames) < 40, np.arange(frames) > 40
    inner = short & (np.arange(frames) > 4)  # past the first key, where the smoothest curve runs straight
    keyed = np.repeat(known[:, :1], 3, axis=1)
    smoothest_root = baselines.smoothest_through_keys(root, keyed)
    cubic_root, cubic_quaternions = baselines.cubic_between_keys(root, quaternions, known)

    guess_root, guess_quaternions = baselines.first_guess(root, quaternions, known)
    key_step = np.abs(np.diff(root[known[:, 0], 0])).repeat(4)[:40]
    departure = np.abs(guess_root - cubic_root)[short, 0]
    assert departure.max() > 0 and np.all(departure <= baselines.SMOOTHEST_DEPARTURE / 4 * key_step + 1e-9)
    assert np.abs(guess_root - root)[inner].mean() < 0.9 * np.abs(cubic_root - root)[inner].mean()
    assert np.abs(guess_quaternions - quaternions)[inner].max() < np.abs(cubic_quaternions - quaternions)[inner].max()
    np.testing.assert_array_equal(guess_root[long], cubic_root[long])
    np.testing.assert_array_equal(guess_quaternions[long], cubic_quaternions[long])

    monkeypatch.setattr(baselines, "SMOOTHEST_DEPARTURE", 1e12)
    trusted_root, trusted_quaternions = baselines.first_guess(root, quaternions, known)
    np.testing.assert_allclose(trusted_root[short], smoothest_root[short], atol=1e-9)
    assert np.abs(trusted_root - root)[inner].max() < 0.6 * np.abs(cubic_root - root)[inner].max()
    assert (
        np.abs(trusted_quaternions - quaternions)[inner].max()
        < 0.5 * np.abs(cubic_quaternions - quaternions)[inner].max()
    )
    at_a_quarter_rate, _ = baselines.first_guess(root, quaternions, known, frame_scale=4.0)
    np.testing.assert_allclose(at_a_quarter_rate, smoothest_root, atol=1e-9)


class RecordingModel(EchoModel):
    """Keeps what the first call hands it: the take's own windows, then its refill with keys held out."""

    def complete(self, root_positions, local_quaternions, known):
        if not hasattr(self, "given"):
            self.given = (root_positions.copy(), local_quaternions.copy(), known.copy())
        return super().complete(root_positions, local_quaternions, known)


def test_short_clip_is_padded_to_one_window_with_the_first_guess():
    """The padded frames continue the motion beyond the last keys, as in a training window."""
    motion = make_motion(num_frames=30)
    known = every_kth_frame(30, 4, 7)
    model = RecordingModel(motion.skeleton)
    filled = engine.fill_motion(motion, known, model)
    assert filled.num_frames == 30
    _, given_quaternions, given_known = model.given
    assert given_known.shape == (2, 65, 4) and not given_known[0, 30:].any()
    padded = np.concatenate([motion.local_quaternions, np.repeat(motion.local_quaternions[-1:], 35, axis=0)])
    padded_known = np.concatenate([known, np.zeros((35, 4), dtype=bool)])
    _, expected = baselines.first_guess(np.zeros((65, 3)), padded, padded_known)
    # joints 1..3 are not turned by the canonical frame
    np.testing.assert_allclose(np.abs((given_quaternions[0, :, 1:] * expected[:, 1:]).sum(-1)), 1.0, atol=1e-9)
    assert not np.allclose(given_quaternions[0, 30:, 1:], given_quaternions[0, 29:30, 1:])


def test_gap_longer_than_the_window_is_refused_with_its_frames():
    motion = make_motion(num_frames=200)
    known = np.zeros((200, 4), dtype=bool)
    known[[0, 1, 150, 199]] = True
    with pytest.raises(engine.FillError, match=r"gap of 148 frames between keys at frames 1 and 150"):
        engine.fill_motion(motion, known, EchoModel(motion.skeleton))


def test_prediction_beyond_the_window_is_refused():
    motion = make_motion(num_frames=200)
    known = np.zeros((200, 4), dtype=bool)
    known[:20] = True
    with pytest.raises(engine.FillError, match="after the last key"):
        engine.fill_motion(motion, known, EchoModel(motion.skeleton))
    # within one window it works, continuing from the last key
    filled = engine.fill_motion(
        Motion(motion.skeleton, motion.root_positions[:70], motion.local_quaternions[:70], motion.frame_time),
        known[:70],
        EchoModel(motion.skeleton),
    )
    assert filled.num_frames == 70


def test_the_spline_carries_a_motion_on_for_the_same_time_at_any_frame_rate():
    """The add-on's model-free method: the first guess alone. Beyond the last key its motion slows to a stop
    in seconds, not in frames: a root moving steadily, keyed for a second, travels about as far after it at 30
    and at 120 fps (counted in frames, a quarter as far at 120), and less than it would at full speed."""
    travel = {}
    for fps in (30, 120):
        seconds = np.arange(2 * fps + 1) / fps
        roots = np.stack([seconds, np.zeros_like(seconds), np.zeros_like(seconds)], -1)
        quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (len(seconds), 1, 1))
        body = Skeleton(names=("Hips",), parents=[-1], offsets=np.zeros((1, 3)))
        known = (seconds <= 1.0)[:, None]
        filled = engine.fill_motion(Motion(body, roots, quaternions, 1 / fps), known, "spline")
        travel[fps] = filled.root_positions[-1, 0] - 1.0
    assert travel[120] == pytest.approx(travel[30], rel=0.15)
    assert 0.0 < travel[30] < 0.5


def test_bad_input_is_refused():
    motion = make_motion(num_frames=40)
    with pytest.raises(engine.FillError, match="nothing is keyed"):
        engine.fill_motion(motion, np.zeros((40, 4), dtype=bool))
    with pytest.raises(engine.FillError, match="shape"):
        engine.fill_motion(motion, np.ones((39, 4), dtype=bool))
    with pytest.raises(engine.FillError, match="unknown method"):
        engine.fill_motion(motion, np.ones((40, 4), dtype=bool), "bezier")
    other = Skeleton(names=("Hips", "Chest"), parents=[-1, 0], offsets=np.zeros((2, 3)))
    model = EchoModel(other)
    with pytest.raises(engine.FillError, match="missing joints: Chest"):
        engine.fill_motion(motion, np.ones((40, 4), dtype=bool), model)


class ShiftingModel(EchoModel):
    """Lifts every hidden root position by a fixed step (up: the canonical frame turns about it): a
    correction that is always wrong."""

    def __init__(self, skeleton, step=(0.0, 5.0, 0.0), frame_time=None):
        super().__init__(skeleton)
        self.step = np.asarray(step)
        self.frame_time = frame_time
        self.window_frames = []

    def complete(self, root_positions, local_quaternions, known):
        self.window_frames.append(known.shape[1])
        roots, quaternions = super().complete(root_positions, local_quaternions, known)
        return np.where(known[..., :1], roots, roots + self.step), quaternions


def test_a_gap_fits_wherever_it_lies():
    """Windows are also centred on each gap, so the longest gap does not depend on where it starts."""
    motion = make_motion(num_frames=212)
    model = EchoModel(motion.skeleton)
    for first_key in range(0, 212 - 65, 5):
        known = np.ones((212, 4), dtype=bool)
        known[first_key + 1 : first_key + 64] = False  # 63 frames between two keys: the most a window holds
        engine.fill_motion(motion, known, model)
    known[first_key + 64] = False
    with pytest.raises(engine.FillError, match="at most 63 frames between two keys"):
        engine.fill_motion(motion, known, model)


def test_a_correction_that_misses_the_held_out_keys_is_mostly_left_out():
    """Every other key left out and refilled: the model's root step misses them all by far more than the
    first guess does, so next to nothing of it is kept; its turns (none) keep their weight."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)  # 18 keyed frames: keys 10, 30, ..., 150 are held out
    model = ShiftingModel(motion.skeleton)
    assert engine.held_out_keys(known, 63).sum() == 8
    evidence = engine.held_out_evidence(model, motion, known, 1.0)
    root_weight, pose_weight = evidence.root_share, evidence.pose_share
    assert root_weight < 0.01 and pose_weight == 1.0  # 8 held-out frames: enough to tell a clear loss
    filled = engine.fill_motion(motion, known, model)
    guess_root, _ = baselines.first_guess(motion.root_positions, motion.local_quaternions, known)
    lift = np.where(known[:, :1], 0.0, root_weight * model.step)
    np.testing.assert_allclose(filled.root_positions - guess_root, lift, atol=1e-9)


def test_the_model_is_weighed_against_the_curves_through_the_keys_left():
    """A take that Blender's curves through every other key already give exactly: at the held-out keys the
    curves through the keys left miss nothing, so a model that moves the take (the root lifted, the pose
    the cubic guess's) does worse than they do, and the fill is the take's curves."""
    take = engine.BezierCurves(make_motion(num_frames=161), every_kth_frame(161, 4, 16)).motion
    known = every_kth_frame(161, 4, 8)  # every other key, 8, 24, ..., held out; gaps longer than the guess's
    curves = engine.BezierCurves(take, known)
    filled = engine.fill_motion(take, known, ShiftingModel(take.skeleton, step=(0.0, 0.05, 0.0)), curves)
    unknown = ~known[:, 0]
    np.testing.assert_allclose(filled.root_positions[unknown], curves.motion.root_positions[unknown], atol=1e-12)
    np.testing.assert_allclose(filled.local_quaternions[unknown], curves.motion.local_quaternions[unknown], atol=1e-12)


def test_in_short_gaps_the_guess_stands_in_for_the_curves_and_in_an_end_gap_where_it_fits_the_end():
    """Keyed every 4 frames (gaps of 3, at most LONGEST_GUESSED_GAP), a model with nothing to add leaves its
    first guess between the inner keys, where the guess is closer to motion than Blender's auto-clamped
    curves; in the first and last gaps, the curves where the take starts or ends at rest (their flat end
    handles fit it: with the key next to that end left out, the curves come closer to it), the guess where
    the take runs on through its outermost key (the guess comes closer)."""
    motion = make_motion(num_frames=41)
    quaternions, roots = motion.local_quaternions.copy(), motion.root_positions.copy()
    quaternions[:9], roots[:9] = quaternions[9], roots[9]  # at rest up to frame 9, moving at the end
    motion = Motion(motion.skeleton, roots, quaternions, motion.frame_time)
    known = every_kth_frame(41, 4, 4)
    curves = engine.BezierCurves(motion, known)
    assert engine.guessed_ends(motion, known, curves, 1.0) == (False, True)
    filled = engine.fill_motion(motion, known, ShiftingModel(motion.skeleton, step=(0.0, 1e-6, 0.0)), curves)
    _, guess_quaternions = baselines.first_guess(motion.root_positions, motion.local_quaternions, known)
    frame, unknown = np.arange(41), ~known[:, 0]
    inner, first, last = unknown & (frame > 4) & (frame < 36), unknown & (frame < 4), unknown & (frame > 36)

    def alignment(a, b):
        return np.abs((a * b).sum(-1)).min()

    for gap in (inner, last):
        assert alignment(guess_quaternions[gap], curves.motion.local_quaternions[gap]) < 1.0 - 1e-6
        assert alignment(filled.local_quaternions[gap], guess_quaternions[gap]) > 1.0 - 1e-12
    assert alignment(filled.local_quaternions[first], curves.motion.local_quaternions[first]) > 1.0 - 1e-12
    # moving at both ends (make_motion's sines), the guess takes both end gaps
    moving = make_motion(num_frames=41)
    assert engine.guessed_ends(moving, known, engine.BezierCurves(moving, known), 1.0) == (True, True)


def test_a_take_at_four_times_the_models_rate_is_filled_at_the_models_rate():
    """A 120 fps take and a 30 fps model: the windows hold a quarter of the frames, and the model's
    change comes back between the keys at the take's rate, none at the keys."""
    motion = make_motion(num_frames=401)
    motion = Motion(motion.skeleton, motion.root_positions, motion.local_quaternions, 1 / 120)
    known = np.zeros((401, 4), dtype=bool)
    known[[0, 80, 200, 320, 400]] = True  # gaps of up to 119 frames: 30 at the model's rate
    model = ShiftingModel(motion.skeleton, frame_time=1 / 30)
    assert engine.frame_scale(model, motion.frame_time) == pytest.approx(4.0)
    step, _ = engine.model_correction(model, motion.root_positions, motion.local_quaternions, known, 4.0)
    assert set(model.window_frames) == {65} and model.calls <= 3  # 101 model frames: windows at 0, 32 and 36
    assert np.abs(step[known[:, 0]]).max() == 0.0
    np.testing.assert_allclose(step[[40, 140, 260, 360]], np.tile(model.step, (4, 1)), atol=1e-9)
    # next to a key the step ramps up over one frame of the model's rate
    np.testing.assert_allclose(step[[1, 2, 3], 1], model.step[1] * np.array([0.25, 0.5, 0.75]))
    # a gap of two of the model's frames keeps the take's own cubic
    known[88] = True
    step, _ = engine.model_correction(model, motion.root_positions, motion.local_quaternions, known, 4.0)
    assert np.abs(step[81:88]).max() == 0.0 and np.abs(step[89:200]).max() > 0.0
    with pytest.raises(engine.FillError, match="does not fit"):
        known[[80, 88, 200]] = False
        engine.fill_motion(motion, known, model)


def test_gap_messages_say_where_the_gap_is_and_the_limit_at_the_takes_rate():
    motion = make_motion(num_frames=200)
    known = np.zeros((200, 4), dtype=bool)
    known[[120, 199]] = True
    with pytest.raises(engine.FillError, match=r"gap of 120 frames before the first key \(frame 120\)"):
        engine.fill_motion(motion, known, EchoModel(motion.skeleton))
    # at 120 fps a 30 fps model's window spans four times the frames, less one of its frames for the keys' moves
    fast = Motion(motion.skeleton, motion.root_positions, motion.local_quaternions, 1 / 120)
    known = np.zeros((200, 4), dtype=bool)
    known[[0, 199]] = True
    engine.fill_motion(fast, known, ShiftingModel(motion.skeleton, frame_time=1 / 30))
    long_take = make_motion(num_frames=400)
    long_take = Motion(long_take.skeleton, long_take.root_positions, long_take.local_quaternions, 1 / 120)
    known = np.zeros((400, 4), dtype=bool)
    known[[0, 300, 399]] = True
    refusal = r"gap of 299 frames between keys at frames 0 and 300.*at most 251 frames"
    with pytest.raises(engine.FillError, match=refusal):
        engine.fill_motion(long_take, known, ShiftingModel(motion.skeleton, frame_time=1 / 30))


def test_the_models_change_stays_within_what_the_keys_move_by():
    """An in-place take (the root still at every key) gets no travel from a model that adds some, beyond
    a twentieth of the body's size; where the keys travel, the path may bend by as much."""
    motion = make_motion(num_frames=60)
    still = np.tile(motion.root_positions[:1], (60, 1))
    known = every_kth_frame(60, 4, 10)
    step = np.tile([30.0, 0.0, 0.0], (60, 1))
    turn = np.tile(rotations.axis_angle_to_quaternion(np.array([0.0, 0.0, 1.0])), (60, 4, 1))
    kept_step, kept_turn = engine.within_the_keys(step, turn, still, motion.local_quaternions, known, motion.skeleton)
    body = engine._body_size(motion.skeleton)
    np.testing.assert_allclose(np.linalg.norm(kept_step, axis=-1), engine.ROOT_STEP_FLOOR * body)
    np.testing.assert_array_equal(kept_turn, turn)
    moving_step, _ = engine.within_the_keys(
        step, turn, motion.root_positions, motion.local_quaternions, known, motion.skeleton
    )
    np.testing.assert_allclose(moving_step[1:9], step[1:9])  # 51 units from key to key: 30 is within that
    # after the last key (a prediction) nothing bounds it
    beyond = every_kth_frame(60, 4, 10)
    beyond[-1] = False
    free_step, _ = engine.within_the_keys(step, turn, still, motion.local_quaternions, beyond, motion.skeleton)
    np.testing.assert_allclose(free_step[51:], step[51:])


def test_a_correction_grows_from_nothing_at_each_of_a_joints_keys():
    """Where the model disagrees with a key, the take eases onto the key instead of jumping onto it."""
    known = np.zeros((12, 2), dtype=bool)
    known[[0, 10], 0] = True  # the root keyed at 0 and 10, the other joint at 0 and 4 only
    known[[0, 4], 1] = True
    step = np.ones((12, 3))
    turn = np.tile(rotations.axis_angle_to_quaternion(np.array([0.0, 0.0, 0.4])), (12, 2, 1))
    ramped_step, ramped_turn = engine.ramped_from_the_keys(step, turn, known)
    frames_from_the_key = np.array([0, 1, 2, 3, 4, 5, 4, 3, 2, 1, 0, 1])  # the root's; after its last key too
    expected = np.minimum(1.0, frames_from_the_key / engine.SHORTEST_KEY_RAMP)
    np.testing.assert_allclose(ramped_step, step * expected[:, None])
    angles = np.linalg.norm(rotations.quaternion_to_axis_angle(ramped_turn), axis=-1)
    np.testing.assert_allclose(angles[:, 0], 0.4 * expected, atol=1e-12)
    other_joint = np.minimum(1.0, np.array([0, 1, 2, 1, 0, 1, 2, 3, 4, 5, 6, 7]) / engine.SHORTEST_KEY_RAMP)
    np.testing.assert_allclose(angles[:, 1], 0.4 * other_joint, atol=1e-12)
    # at twice the model's frame rate the ramp takes twice the frames
    slow_step, _ = engine.ramped_from_the_keys(step, turn, known, scale=2.0)
    np.testing.assert_allclose(slow_step[:, 0], np.minimum(1.0, frames_from_the_key / (2 * engine.SHORTEST_KEY_RAMP)))


def test_on_another_body_the_fill_eases_onto_the_keys_the_slower_the_less_it_gains():
    """A correction the held-out keys confirm (the take's frames lie 0.05 above the keys' curve, the model lifts
    by as much) is kept whole on the model's own body; on another it grows from nothing at each key, so the
    take does not jump onto a key in one frame: over SHORTEST_KEY_RAMP frames where it leaves none of the
    held-out keys' miss, over LONGEST_KEY_RAMP frames times the share of the miss it leaves where it leaves some."""
    motion = make_motion(num_frames=121)
    known = every_kth_frame(121, 4, 10)
    walk = np.arange(121)[:, None] * [2.5, 0.0, 0.0] + [0.0, 90.0, 0.0]  # a path the keys' cubic gets right
    lift = np.where(np.arange(121) % 20 == 0, 0.0, 0.05)[:, None] * [0.0, 1.0, 0.0]  # every other key too
    lifted = Motion(motion.skeleton, walk + lift, motion.local_quaternions, motion.frame_time)
    skeleton = motion.skeleton
    other_body = Skeleton(skeleton.names, skeleton.parents, 1.5 * skeleton.offsets)
    rig_take = Motion(other_body, lifted.root_positions, lifted.local_quaternions, lifted.frame_time)
    model = ShiftingModel(skeleton, step=(0.0, 0.05, 0.0))
    guess, _ = baselines.first_guess(lifted.root_positions, lifted.local_quaternions, known)
    own_lift = (engine.fill_motion(lifted, known, model).root_positions - guess)[:, 1]
    rig_lift = (engine.fill_motion(rig_take, known, model).root_positions - guess)[:, 1]
    mid_gap, next_to_a_key = [15, 55, 95], [11, 59, 101]
    np.testing.assert_allclose(own_lift[mid_gap], 0.05, rtol=0.05)
    np.testing.assert_allclose(own_lift[next_to_a_key], 0.05, rtol=0.05)
    np.testing.assert_allclose(rig_lift[mid_gap], 0.05, rtol=0.05)
    np.testing.assert_allclose(rig_lift[next_to_a_key], 0.05 / engine.SHORTEST_KEY_RAMP, rtol=0.05)

    # held-out keys lifted by 0.05 and 0.15 in turn, the model lifting all by 0.1: it leaves part of the miss
    uneven = np.where((np.arange(121) // 20) % 2 == 0, 0.05, 0.15)[:, None] * (lift > 0)
    uneven_take = Motion(other_body, walk + uneven, motion.local_quaternions, motion.frame_time)
    halfway = ShiftingModel(skeleton, step=(0.0, 0.1, 0.0))
    evidence = engine.held_out_evidence(halfway, uneven_take, known, 1.0)
    ramp = engine.LONGEST_KEY_RAMP * evidence.root_miss_left
    assert 5 < ramp < 10  # eased in over more frames than half a gap, none of the held-out keys' frames
    guess, _ = baselines.first_guess(uneven_take.root_positions, uneven_take.local_quaternions, known)
    rig_lift = (engine.fill_motion(uneven_take, known, halfway).root_positions - guess)[:, 1]
    np.testing.assert_allclose(rig_lift[next_to_a_key], evidence.root_share * 0.1 / ramp, rtol=0.05)
    np.testing.assert_allclose(rig_lift[mid_gap], evidence.root_share * 0.1 * 5 / ramp, rtol=0.05)


def test_a_model_that_changes_next_to_nothing_leaves_the_takes_curves():
    """A model whose change is a sliver of what the first guess misses by at the held-out keys (SMALLEST_CHANGE)
    has nothing to add: the fill keeps the curves the keys already have, not the guess the model left as it
    was; a change of half the guess's miss is kept whole."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)
    curves = engine.BezierCurves(motion, known)
    unknown = ~known[:, 0]
    still = engine.fill_motion(motion, known, ShiftingModel(motion.skeleton, step=(0.0, 1e-6, 0.0)), curves)
    np.testing.assert_allclose(still.root_positions[unknown], curves.motion.root_positions[unknown], atol=1e-4)
    np.testing.assert_allclose(still.local_quaternions[unknown], curves.motion.local_quaternions[unknown], atol=1e-9)
    evidence = engine.HeldOutEvidence(1.0, 1.0, 2.0, 2.0, 0.5, 0.5, bounds_the_gaps=True, frames=8)
    assert evidence.root_weight(1.0) == 1.0
    assert evidence.root_weight(2.0 * engine.SMALLEST_CHANGE) == 1.0
    halfway = (engine.NOTHING_TO_ADD + engine.SMALLEST_CHANGE) / 2
    assert evidence.root_weight(2.0 * halfway) == pytest.approx(0.5)
    assert evidence.root_weight(2.0 * engine.NOTHING_TO_ADD) == 0.0
    assert evidence.root_weight(0.0) == 0.0
    assert evidence.root_weight(8.0) == pytest.approx(engine.LARGEST_CHANGE * 2.0 / 8.0)


def test_short_gaps_at_another_frame_rate_keep_the_keys_cubic():
    """At 120 fps keyed every 8 frames no gap is three of the model's frames long: the model may change no
    frame, and the fill is the engine's cubic through the keys, not a blend back towards the take's curves
    for a model that did nothing."""
    motion = make_motion(num_frames=161)
    fast = Motion(motion.skeleton, motion.root_positions, motion.local_quaternions, 1 / 120)
    known = every_kth_frame(161, 4, 8)
    curves = engine.BezierCurves(fast, known)
    model = ShiftingModel(motion.skeleton, frame_time=1 / 30)
    other_body = Skeleton(motion.skeleton.names, motion.skeleton.parents, 1.5 * motion.skeleton.offsets)
    rig_take = Motion(other_body, fast.root_positions, fast.local_quaternions, fast.frame_time)
    filled = engine.fill_motion(rig_take, known, model, curves)
    cubic, _ = baselines.first_guess(fast.root_positions, fast.local_quaternions, known, frame_scale=4.0)
    unknown = ~known[:, 0]
    np.testing.assert_allclose(filled.root_positions[unknown], cubic[unknown], atol=1e-9)


def test_progress_counts_every_window_the_model_fills():
    motion = make_motion(num_frames=300)
    known = every_kth_frame(300, 4, 10)
    model = EchoModel(motion.skeleton)
    counts = []
    original = model.complete

    def counting(root_positions, local_quaternions, known_windows):
        counts.append(len(root_positions))
        return original(root_positions, local_quaternions, known_windows)

    model.complete = counting
    told = []
    engine.fill_motion(motion, known, model, progress=told.append)
    assert told == counts and sum(told) > 1  # the fill's windows and the held-out refill's
    assert engine.windows_to_fill(motion, known, model) == sum(told)
    fast = Motion(motion.skeleton, motion.root_positions, motion.local_quaternions, 1 / 120)
    model.frame_time = 1 / 30
    told.clear()
    engine.fill_motion(fast, known, model, progress=told.append)
    # 75 frames at the model's rate: two windows, and two more for the refill with keys held out
    assert engine.windows_to_fill(fast, known, model) == sum(told) == 4
    assert engine.windows_to_fill(motion, known, "interpolation") == 0


def test_the_first_guess_depends_on_the_known_values_only():
    """The engine hands the guess on as the clip to fill, instead of computing it again."""
    motion = make_motion(num_frames=200)
    known = every_kth_frame(200, 4, 7)
    known[50:60, 2] = True
    known[-15:] = False
    for scale in (1.0, 4.0):
        guess = baselines.first_guess(motion.root_positions, motion.local_quaternions, known, scale)
        again = baselines.first_guess(*guess, known, scale)
        np.testing.assert_array_equal(again[0], guess[0])
        np.testing.assert_array_equal(again[1], guess[1])


def test_windows_every_half_window_and_centred_only_on_gaps_none_holds():
    known = every_kth_frame(1000, 4, 10)
    starts = engine._window_starts(known, 65)
    np.testing.assert_array_equal(starts, np.append(np.arange(0, 936, 32), 935))  # each frame in two windows
    known[:] = False
    known[[0, 30, 90, 999]] = True  # 59 frames between keys 30 and 90: no regular window holds both
    known[91:] = True
    starts = engine._window_starts(known, 65)
    assert set(starts) - set(np.arange(0, 936, 32)) - {935} == {28}  # centred on frames 30 to 90


def test_held_out_evidence_costs_a_few_windows_however_long_the_take():
    assert engine.evidence_spans(390, 65) == [slice(0, 390)]  # the whole take, up to EVIDENCE_WINDOWS windows
    spread = engine.evidence_spans(100_000, 65)
    assert len(spread) == engine.EVIDENCE_WINDOWS and spread[0].start == 0 and spread[-1].stop == 100_000
    assert all(part.stop - part.start == 65 for part in spread)
    motion = make_motion(num_frames=3000)
    model = EchoModel(motion.skeleton)
    calls = []
    engine.fill_motion(motion, every_kth_frame(3000, 4, 10), model, progress=calls.append)
    regular = (3000 - 65) // 32 + 2  # every half window and the last
    assert sum(calls) == regular + engine.EVIDENCE_WINDOWS


def test_only_a_take_of_the_models_own_body_gets_the_prior(monkeypatch):
    """What draws the model's share towards 1 (PRIOR_HELD_OUT_FRAMES) is what its own data earned: on a
    body of other proportions (another rig's) only the take's held-out keys count."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)
    model = ShiftingModel(motion.skeleton, step=(0.0, 0.05, 0.0))  # small beside the guess's misses: no clear loss
    skeleton = motion.skeleton
    other_body = Skeleton(skeleton.names, skeleton.parents, 1.5 * skeleton.offsets)
    rig_take = Motion(other_body, motion.root_positions, motion.local_quaternions, motion.frame_time)
    own_share = engine.held_out_evidence(model, motion, known, 1.0).root_share
    other_share = engine.held_out_evidence(model, rig_take, known, 1.0).root_share
    # the root's offset places the body (Bandai-Namco's files differ in it by metres): the same body
    placed = skeleton.offsets.copy()
    placed[0] += [0.0, 400.0, 0.0]
    placed_take = Motion(
        Skeleton(skeleton.names, skeleton.parents, placed),
        motion.root_positions,
        motion.local_quaternions,
        motion.frame_time,
    )
    assert engine.held_out_evidence(model, placed_take, known, 1.0).root_share == own_share
    monkeypatch.setattr(engine, "PRIOR_HELD_OUT_FRAMES", 0.0)
    assert other_share == engine.held_out_evidence(model, motion, known, 1.0).root_share < own_share


def test_on_another_body_a_few_held_out_keys_leave_the_takes_curves():
    """Three keys held out of a short take, all its inner ones, tell too little (FRAMES_TO_TELL) to trust the
    model on a body that is not its own: the fill is the curves the animator has; on the model's own body
    the same evidence, drawn by the prior, keeps some of the model's correction."""
    motion = make_motion(num_frames=41)
    known = every_kth_frame(41, 4, 10)  # keys 0, 10, 20, 30, 40: 10 and 30 held out, and 20 in a second refill
    model = ShiftingModel(motion.skeleton, step=(0.0, 0.05, 0.0))
    curves = engine.BezierCurves(motion, known)
    skeleton = motion.skeleton
    other_body = Skeleton(skeleton.names, skeleton.parents, 1.5 * skeleton.offsets)
    rig_take = Motion(other_body, motion.root_positions, motion.local_quaternions, motion.frame_time)
    assert engine.held_out_evidence(model, rig_take, known, 1.0).frames == 3 < engine.FRAMES_TO_TELL
    unknown = ~known[:, 0]
    on_the_rig = engine.fill_motion(rig_take, known, model, curves)
    np.testing.assert_allclose(on_the_rig.root_positions[unknown], curves.motion.root_positions[unknown])
    own = engine.fill_motion(motion, known, model, curves)
    assert not np.allclose(own.root_positions[unknown], curves.motion.root_positions[unknown])


def test_on_another_body_a_short_take_is_told_by_both_halves_of_its_keys():
    """Where every other key would leave fewer than FRAMES_TO_TELL held out on another body, the keys between
    them are held out too, in a second refill (counted in the progress); on the model's own body, where the
    prior speaks for it, every other key alone."""
    motion = make_motion(num_frames=61)
    known = every_kth_frame(61, 4, 10)  # keys 0, 10, ..., 60: 10, 30 and 50 held out, then 20 and 40
    skeleton = motion.skeleton
    rig_take = Motion(
        Skeleton(skeleton.names, skeleton.parents, 1.5 * skeleton.offsets),
        motion.root_positions,
        motion.local_quaternions,
        motion.frame_time,
    )
    model = EchoModel(skeleton)
    assert engine.held_out_evidence(model, motion, known, 1.0).frames == 3
    assert engine.held_out_evidence(model, rig_take, known, 1.0).frames == 5 == engine.FRAMES_TO_TELL
    told = []
    engine.fill_motion(rig_take, known, model, progress=told.append)
    assert engine.windows_to_fill(rig_take, known, model) == sum(told) == 3  # the take and its two refills
    told.clear()
    engine.fill_motion(motion, known, model, progress=told.append)
    assert engine.windows_to_fill(motion, known, model) == sum(told) == 2


def test_on_another_body_a_take_with_no_key_to_hold_out_keeps_its_curves():
    """Two keys, one gap: no key can be held out, so nothing speaks for the model on a body not its own, and
    the fill is the take's curves (on its own body the model is trusted; without curves, as in Predict
    Continuation, there is nothing to lean on)."""
    motion = make_motion(num_frames=40)
    known = np.zeros((40, 4), dtype=bool)
    known[[0, 39]] = True
    model = ShiftingModel(motion.skeleton, step=(0.0, 0.05, 0.0))
    other_body = Skeleton(motion.skeleton.names, motion.skeleton.parents, 1.5 * motion.skeleton.offsets)
    rig_take = Motion(other_body, motion.root_positions, motion.local_quaternions, motion.frame_time)
    assert engine.held_out_evidence(model, rig_take, known, 1.0) is None
    curves = engine.BezierCurves(rig_take, known)
    unknown = ~known[:, 0]
    on_the_rig = engine.fill_motion(rig_take, known, model, curves)
    np.testing.assert_allclose(on_the_rig.root_positions[unknown], curves.motion.root_positions[unknown])
    own = engine.fill_motion(motion, known, model, engine.BezierCurves(motion, known))
    assert not np.allclose(own.root_positions[unknown], curves.motion.root_positions[unknown])
    without_curves = engine.fill_motion(rig_take, known, model)
    guess, _ = baselines.first_guess(rig_take.root_positions, rig_take.local_quaternions, known)
    assert np.abs(without_curves.root_positions - guess)[unknown, 1].max() > 0.01


def test_on_another_body_the_share_is_what_the_held_out_frames_make_sure_of():
    """Without the prior, the share of the model's correction is the least-squares estimate less a standard
    error (SURE_ERRORS): held-out frames that agree with each other keep about all of it, the same mean
    evidence scattered between frames that gain much and frames that lose keeps much less."""
    rng = np.random.default_rng(3)
    correction = rng.normal(size=(12, 21, 3))
    consistent = 0.8 * correction + 0.01 * rng.normal(size=correction.shape)
    scattered = correction * np.where(np.arange(12) % 2, 2.4, -0.8)[:, None, None]  # the same mean: 0.8
    sure = engine._least_squares_share(consistent, correction, 12, 0.0)
    unsure = engine._least_squares_share(scattered, correction, 12, 0.0)
    assert 0.75 < sure < 0.8
    assert unsure < 0.5 * sure
    # the prior of the model's own body draws the same scattered evidence towards 1 instead
    assert engine._least_squares_share(scattered, correction, 12, engine.PRIOR_HELD_OUT_FRAMES) > 0.8


class TurningModel(EchoModel):
    """Turns the spine about x at every hidden frame, by ``angle`` times a power of the frame's distance from
    the nearest key: power 0 changes a take keyed every 10 frames as much as it with every other key left out
    (it invents motion), power 2 far less (its change shrinks with the gaps, as a first guess's miss does)."""

    def __init__(self, skeleton, angle, power, joint=1):
        super().__init__(skeleton)
        self.angle, self.power, self.joint = angle, power, joint

    def complete(self, root_positions, local_quaternions, known):
        roots, quaternions = super().complete(root_positions, local_quaternions, known)
        for window in range(len(known)):
            distance = engine._frames_to_nearest_key(known[window][:, self.joint : self.joint + 1])[:, 0]
            angles = self.angle * distance.astype(float) ** self.power
            turn = rotations.axis_angle_to_quaternion(np.stack([angles, 0 * angles, 0 * angles], -1))
            quaternions[window, :, self.joint] = rotations.quaternion_multiply(turn, quaternions[window, :, self.joint])
        return roots, quaternions


def test_a_model_that_changes_dense_keys_as_much_as_sparse_ones_leaves_the_first_guess(monkeypatch):
    """Keys twice as close leave the first guess a fraction of its miss; a model that changes the pose as much
    either way is inventing motion (Bandai-Namco-1's byebye and kick, which it was not trained on), and the fill
    is the guess, root and pose, even where the held-out keys would have kept some of its change. A model whose
    change shrinks with the gaps keeps its weights."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)
    # the keys that the held-out check leaves out (10, 30, ...) turned as the inventing model turns, so that
    # they speak for it
    held_out = engine.held_out_keys(known, 63)
    turn = rotations.axis_angle_to_quaternion(np.array([0.05, 0.0, 0.0]))
    quaternions = motion.local_quaternions.copy()
    quaternions[held_out, 1] = rotations.quaternion_multiply(turn, quaternions[held_out, 1])
    motion = Motion(motion.skeleton, motion.root_positions, quaternions, motion.frame_time)
    guess_roots, guess_quaternions = baselines.first_guess(motion.root_positions, motion.local_quaternions, known)
    inventing = engine.fill_motion(motion, known, TurningModel(motion.skeleton, angle=0.05, power=0))
    np.testing.assert_allclose(inventing.local_quaternions, guess_quaternions, atol=1e-12)
    np.testing.assert_allclose(inventing.root_positions, guess_roots, atol=1e-12)
    proportionate = engine.fill_motion(motion, known, TurningModel(motion.skeleton, angle=0.002, power=2))

    monkeypatch.setattr(engine, "UNCHANGED_BY_KEYS", 100.0)  # the ratio no longer turns the model down
    monkeypatch.setattr(engine, "PROPORTIONATE_CHANGE", 99.0)
    unchecked = engine.fill_motion(motion, known, TurningModel(motion.skeleton, angle=0.05, power=0))
    assert np.abs(unchecked.local_quaternions - guess_quaternions).max() > 1e-3
    unchecked = engine.fill_motion(motion, known, TurningModel(motion.skeleton, angle=0.002, power=2))
    np.testing.assert_array_equal(proportionate.local_quaternions, unchecked.local_quaternions)
    assert np.abs(proportionate.local_quaternions - guess_quaternions).max() > 1e-4


def test_against_the_curves_a_correction_that_gains_little_on_the_held_out_keys_is_left_out(monkeypatch):
    """Held-out keys that the model's whole correction misses by 95 % of the curves' squared miss (a gain
    below SMALLEST_CLEAR_GAIN, no sign of one in the take's own gaps) leave the fill on the curves; at
    85 % it keeps half its weight, at 50 % all of it. Without curves (the first guess as the base) the
    gain is not asked for."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)
    curves = engine.BezierCurves(motion, known)
    model = ShiftingModel(motion.skeleton, step=(0.0, 0.5, 0.0))
    unknown = ~known[:, 0]

    def root_lift(miss_left: float, curves=curves) -> float:
        """The share of the model's root step kept, the way from the base to the corrected root (least squares)."""
        evidence = engine.HeldOutEvidence(1.0, 1.0, 1.0, 1.0, miss_left, 1.0, bounds_the_gaps=True, frames=8)
        monkeypatch.setattr(engine, "_held_out_evidence", lambda *args, **kwargs: evidence)
        filled = engine.fill_motion(motion, known, model, curves)
        guess_roots, _ = baselines.first_guess(motion.root_positions, motion.local_quaternions, known)
        base_roots = guess_roots if curves is None else curves.motion.root_positions
        kept, way = (filled.root_positions - base_roots)[unknown], (guess_roots + model.step - base_roots)[unknown]
        return float((kept * way).sum() / (way * way).sum())

    assert root_lift(0.95) == 0.0
    assert root_lift(0.85) == pytest.approx(0.5)
    assert root_lift(0.5) == pytest.approx(1.0)
    assert root_lift(0.95, curves=None) == pytest.approx(1.0)


def test_against_the_curves_a_root_that_its_keys_all_but_place_keeps_them(monkeypatch):
    """Where the first guess misses the held-out root keys by less than SMALLEST_ROOT_MISS of the body's size
    (a take standing in place), the root keeps its curves however much the model gains on those keys; a miss
    a little larger lets the same correction through."""
    motion = make_motion(num_frames=170)
    known = every_kth_frame(170, 4, 10)
    curves = engine.BezierCurves(motion, known)
    body = engine._body_size(motion.skeleton)
    unknown = ~known[:, 0]

    def root_moved(miss_share: float) -> float:
        """How far the fill moves the hidden roots off the curves (the largest distance), for a model whose
        step, and the first guess's miss at the held-out keys, are ``miss_share`` of the body's size."""
        miss = miss_share * body
        evidence = engine.HeldOutEvidence(1.0, 1.0, miss, 1.0, 0.5, 1.0, bounds_the_gaps=True, frames=8)
        monkeypatch.setattr(engine, "_held_out_evidence", lambda *args, **kwargs: evidence)
        filled = engine.fill_motion(motion, known, ShiftingModel(motion.skeleton, step=(0.0, miss, 0.0)), curves)
        return float(np.abs(filled.root_positions - curves.motion.root_positions)[unknown].max())

    assert root_moved(0.8 * engine.SMALLEST_ROOT_MISS) == 0.0
    assert root_moved(1.2 * engine.SMALLEST_ROOT_MISS) > 0.5 * 1.2 * engine.SMALLEST_ROOT_MISS * body
