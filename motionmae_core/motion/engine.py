"""The one call that fills motion: known keys in, completed motion out.

In-betweening, keyframe infill and prediction are all just a "known" mask
(frames x joints) over a clip. ``fill_motion`` runs a baseline or a model
over it; a model sees the clip, first filled by a cubic curve between the
keys (in short gaps the smoothest curve through them) and damped extrapolation
beyond them (the guess the model corrects, :func:`.baselines.first_guess`), in
overlapping windows of its own length, each put in the canonical frame of that guess (:mod:`.framing`), and
the windows are blended where they overlap. Known values come back bit-identical.

What the model changes in the guess is kept only as far as the take supports it:
a take at another frame rate is filled at the model's (:func:`model_correction`),
the root stays within the path its keys give (:func:`within_the_keys`), and the
take is filled once more with every other key left out, to see whether the model
beats the curves those fewer keys give there (:func:`held_out_evidence`, scored on the
take's own skeleton, which may be a rig's proportions; on a body other than the model's
the model gets no trust its own data earned it); where it does not, the result leans
towards the caller's curves (what an animator already has; in short gaps between inner keys
the guess, which is closer to motion there: :data:`LONGEST_GUESSED_GAP`) or the guess; and
no bone turns in one frame by more than those would (:mod:`.snaps`).

This module runs inside Blender, so it imports numpy only; a model is any
object with ``window_length``, ``skeleton`` and
``complete(root_positions, local_quaternions, known)`` on numpy batches, and
optionally ``frame_time`` (seconds per frame of its training data).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from . import baselines, fcurves, framing, rotations, snaps
from .framing import REFERENCE_FRAME
from .skeleton import Motion, Skeleton, forward_kinematics_quaternion

# The rate the first guess's frame counts are in where no model says (Bandai-Namco's, where they were set).
SPLINE_FRAME_TIME = 1 / 30


def _spline(root_positions, local_quaternions, known, frame_time):
    """The first guess a model corrects, on its own (:func:`.baselines.first_guess`)."""
    scale = SPLINE_FRAME_TIME / frame_time if frame_time else 1.0
    return baselines.first_guess(root_positions, local_quaternions, known, scale)


# Each baseline: (root positions, local quaternions, known, seconds per frame) -> (root positions, quaternions).
# "spline" is what the add-on offers without a model: on the rig benchmark's third-party clips 0.75x / 0.77x /
# 0.90x the error of Blender's Bezier keys at keys every 5 / 10 / 20 frames (medians), where "interpolation"
# (the LAFAN1 baseline) is 1.15x / 1.06x / 1.00x.
BASELINES = {
    "interpolation": lambda roots, quaternions, known, _: baselines.interpolate_between_keys(roots, quaternions, known),
    "spline": _spline,
    "zero_velocity": lambda roots, quaternions, known, _: baselines.zero_velocity(roots, quaternions, known),
}
WINDOWS_PER_BATCH = 32
Progress = Callable[[int], None]  # told how many windows a batch of the model has just filled


class FillError(ValueError):
    """The input cannot be filled as asked; the message says why."""


class MotionModel(Protocol):
    window_length: int
    skeleton: Skeleton

    def complete(
        self, root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


class Curves(Protocol):
    """The curves an animator already has through a take's keys (Blender's F-curves)."""

    motion: Motion  # the take on every frame, as its keys give it

    def through(self, frames: slice, known: np.ndarray) -> Motion:
        """The take's ``frames`` as its keys on ``known`` (of those frames) alone would give them."""
        ...


@dataclass(frozen=True)
class BezierCurves:
    """Blender's default curves through a take's keys: a Bezier F-curve per quaternion component and per
    root axis through the values on ``known`` (:func:`.fcurves.bezier_through_keys`), the quaternions
    normalised as Blender does when it poses a bone. For takes from files; a rig's curves are its own."""

    take: Motion
    known: np.ndarray

    @cached_property
    def motion(self) -> Motion:
        return self.through(slice(None), self.known)

    def through(self, frames: slice, known: np.ndarray) -> Motion:
        take = self.take
        roots, quaternions = take.root_positions[frames].copy(), take.local_quaternions[frames].copy()
        for joint in np.flatnonzero(known.any(axis=0)):
            quaternions[:, joint] = fcurves.bezier_through_keys(quaternions[:, joint], known[:, joint])
        if known[:, 0].any():
            roots = fcurves.bezier_through_keys(roots, known[:, 0])
        return Motion(take.skeleton, roots, rotations.normalize_quaternion(quaternions), take.frame_time, take.name)


def fill_motion(
    motion: Motion,
    known: np.ndarray,
    method: str | MotionModel = "interpolation",
    curves: Curves | None = None,
    progress: Progress | None = None,
) -> Motion:
    """Completes ``motion`` where ``known`` (T, J) is False.

    With a model, ``curves`` are what the keys already give (Blender's curves through the animator's
    keys): the model's fill is weighed against them on keys held out of the take (the curves through
    the keys left, :func:`held_out_evidence`), and where it does no better the result leans towards
    them (in gaps of at most LONGEST_GUESSED_GAP model frames between inner keys, towards the first guess)
    or, without them, towards the first guess. ``progress`` is called with the number of windows
    each batch of the model filled."""
    known = np.asarray(known, dtype=bool)
    if known.shape != motion.local_quaternions.shape[:2]:
        raise FillError(f"known mask has shape {known.shape}, the motion has {motion.local_quaternions.shape[:2]}")
    if known.any(axis=1).sum() < 1:
        raise FillError("nothing is keyed: at least one keyed frame is needed")
    if isinstance(method, str):
        if method not in BASELINES:
            raise FillError(f"unknown method {method!r}; choose one of {sorted(BASELINES)} or a model")
        root_positions, local_quaternions = BASELINES[method](
            motion.root_positions, motion.local_quaternions, known, motion.frame_time
        )
    else:
        _check_skeleton(method.skeleton, motion.skeleton)
        root_positions, local_quaternions = _fill_with_model(method, motion, known, curves, progress)

    # filled frames on the hemisphere of the frame before them, so that keys through them take the short way
    local_quaternions = rotations.remove_quaternion_sign_flips(local_quaternions, keep=known)
    local_quaternions = np.where(known[..., None], motion.local_quaternions, local_quaternions)
    root_positions = np.where(known[:, :1], motion.root_positions, root_positions)
    return Motion(motion.skeleton, root_positions, local_quaternions, motion.frame_time, motion.name)


def windows_to_fill(motion: Motion, known: np.ndarray, method: str | MotionModel) -> int:
    """How many windows ``fill_motion`` runs the model on (none for a baseline): what its progress counts to."""
    if isinstance(method, str):
        return 0
    if method.skeleton.names != motion.skeleton.names:
        return 0  # fill_motion refuses it
    window, scale = method.window_length, frame_scale(method, motion.frame_time)
    known = np.asarray(known, dtype=bool)

    def windows(known_frames: np.ndarray) -> int:
        model_known = known_frames if scale == 1.0 else _keys_at_model_rate(known_frames, scale) >= 0
        return len(_window_starts(model_known, window))

    held_out_sets = _held_out_sets(known, window, scale, another_body=not _prior_frames(method, motion))
    return windows(known) + sum(windows(known[frames] & ~held_out[:, None]) for frames, held_out, _ in held_out_sets)


def _window_span(window: int, scale: float) -> int:
    """The take's frames that one window of the model's rate spans."""
    return int(np.floor((window - 1) * scale + 1e-9)) + 1


def _check_skeleton(model_skeleton: Skeleton, skeleton: Skeleton) -> None:
    if model_skeleton.names != skeleton.names:
        missing = sorted(set(model_skeleton.names) - set(skeleton.names))
        raise FillError(
            f"the motion's skeleton ({skeleton.num_joints} joints) is not the model's ({model_skeleton.num_joints} "
            f"joints); missing joints: {', '.join(missing) or 'none (order differs)'}"
        )


def frame_scale(model: MotionModel, frame_time: float) -> float:
    """Frames of a take at ``frame_time`` seconds per frame to one frame of the model's rate (4 for a
    120 fps take and a 30 fps model; 1 where the model does not say its rate)."""
    model_frame_time = getattr(model, "frame_time", None)
    if not model_frame_time or not frame_time or abs(model_frame_time / frame_time - 1.0) < 1e-3:
        return 1.0
    return model_frame_time / frame_time


@dataclass(frozen=True)
class _Guess:
    """A take's first guess (its unknown values guessed from the known ones alone) and what it knows."""

    roots: np.ndarray  # (T, 3)
    quaternions: np.ndarray  # (T, J, 4)
    known: np.ndarray  # (T, J)


def _first_guess(root_positions, local_quaternions, known, scale: float = 1.0) -> _Guess:
    return _Guess(*baselines.first_guess(root_positions, local_quaternions, known, scale), known)


@dataclass(frozen=True)
class _WindowPlan:
    """A take's first guess, the same at the model's rate, that padded with unknown frames to at least one
    window, and the windows of the model's rate that fill it: where each starts, and for each of its frames
    the joints whose keys around that frame it holds."""

    take: _Guess
    at_model_rate: _Guess
    padded: _Guess
    starts: np.ndarray  # (N,)
    holds_keys: np.ndarray  # (N, W, J)


def _fill_with_model(model: MotionModel, motion: Motion, known: np.ndarray, curves: Curves | None, progress=None):
    """The first guess at the take's rate, corrected by the model at its own rate, as far as the held-out
    keys say the correction beats the take's curves (or, without them, the guess). The take and its
    refills with keys held out go through the model together, in full batches."""
    scale = frame_scale(model, motion.frame_time)
    take = _first_guess(motion.root_positions, motion.local_quaternions, known, scale)
    plan = _plan_windows(model, take, scale)
    refills = _held_out_refills(model, motion, known, scale)
    plans = [plan] + [refill.plan for refill in refills]
    corrections = _corrections(model, plans, scale, progress)
    prior_frames = _prior_frames(model, motion)
    ends = (False, False) if curves is None else guessed_ends(motion, known, curves, scale)
    bases = _bases_at_held_out_keys(refills, curves, scale, ends)
    if not prior_frames:  # another body
        ramp_frames = _ramp_frames(motion, known, refills, corrections[1:], scale, bases)
        corrections = [
            ramped_from_the_keys(*change, planned.take.known, scale, ramp_frames)
            for change, planned in zip(corrections, plans, strict=True)
        ]
    (root_step, turns), *refill_corrections = corrections
    guess_roots, guess_quaternions = take.roots, take.quaternions
    corrected_roots = guess_roots + root_step
    corrected_quaternions = rotations.quaternion_multiply(guess_quaternions, turns)
    evidence = _held_out_evidence(motion, known, refills, refill_corrections, prior_frames, bases)
    # the frames the model may change (a take at 60 fps keyed every 5 frames has none: the keys' cubic stays)
    correctable = _correctable(known, scale).any(axis=1)
    root_weight, pose_weight = 1.0, 1.0
    if evidence is not None and correctable.any():
        pose_changes = _pose_distances(motion.skeleton, guess_quaternions, corrected_quaternions)
        root_change = np.linalg.norm(root_step[correctable], axis=-1).mean()
        in_proportion = _proportion_weight(
            _change_ratio(motion.skeleton, known, pose_changes, refills, refill_corrections, scale)
        )
        root_weight = in_proportion * evidence.root_weight(root_change)
        pose_weight = in_proportion * evidence.pose_weight(float(pose_changes[correctable].mean()))
        if curves is not None and evidence.frames >= FRAMES_TO_TELL:
            root_weight *= _clear_gain_weight(evidence.root_miss_left)
            pose_weight *= _clear_gain_weight(evidence.pose_miss_left)
            if evidence.root_guess_error < SMALLEST_ROOT_MISS * _body_size(motion.skeleton):
                root_weight = 0.0
    elif correctable.any() and curves is not None and not prior_frames:
        # another body, and no key to hold out: nothing shows that the model beats the curves (as with fewer
        # than FRAMES_TO_TELL held-out keys; the rig benchmark's 22-frame zombie run keyed every 20: 1.002x)
        root_weight, pose_weight = 0.0, 0.0
    if curves is None:
        base_roots, base_quaternions = guess_roots, guess_quaternions
    else:
        base_roots, base_quaternions = _curves_or_the_guess(
            known,
            scale,
            (curves.motion.root_positions, curves.motion.local_quaternions),
            (guess_roots, guess_quaternions),
            ends,
        )
    filled_roots = base_roots + root_weight * (corrected_roots - base_roots)
    filled_quaternions = rotations.quaternion_slerp(base_quaternions, corrected_quaternions, pose_weight)
    curve_quaternions = None if curves is None else curves.motion.local_quaternions
    return filled_roots, snaps.without_new_snaps(
        filled_quaternions, base_quaternions, known, motion.skeleton, curve_quaternions
    )


def model_correction(
    model: MotionModel,
    root_positions: np.ndarray,
    local_quaternions: np.ndarray,
    known: np.ndarray,
    scale: float,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """What the model changes in the first guess: per frame of the take the root's step (T, 3) and each
    joint's turn after its guessed rotation (T, J, 4), none at known frames, the root's within what the
    keys around it move by (:func:`within_the_keys`).

    A take at another frame rate than the model's is filled at the model's rate: each key moves to the
    nearest frame of that rate, and the model's changes there are carried back to the take's frames
    by interpolation, so the keys' own curve between keys keeps the take's timing."""
    take = _first_guess(root_positions, local_quaternions, known, scale)
    return _corrections(model, [_plan_windows(model, take, scale)], scale, progress)[0]


def _corrections(model, plans: list[_WindowPlan], scale: float, progress=None):
    """:func:`model_correction` of each planned take, all their windows through the model together."""
    return [
        _change_to_the_guess(plan, filled, scale, model.skeleton)
        for plan, filled in zip(plans, _fill_windows(model, plans, progress), strict=True)
    ]


def _change_to_the_guess(plan: _WindowPlan, filled, scale: float, skeleton: Skeleton):
    """The root's step and the joints' turns from a take's first guess to the model's fill of it at the
    model's rate, carried back to the take's rate."""
    at_model_rate, take = plan.at_model_rate, plan.take
    step, turn = _difference(at_model_rate.roots, at_model_rate.quaternions, *filled, at_model_rate.known)
    if scale != 1.0:
        step, turn = baselines.resample(step, turn, np.arange(len(take.known)) / scale)
        unchanged = ~_correctable(take.known, scale)
        step = np.where(unchanged[:, :1], 0.0, step)
        turn = np.where(unchanged[..., None], [1.0, 0.0, 0.0, 0.0], turn)
    return within_the_keys(step, turn, take.roots, take.quaternions, take.known, skeleton)


# On a body not the model's own, a correction grows from nothing at each of a joint's keys, over more frames
# (of the model's rate) the less it gains on the held-out keys. Those keys, each in the middle of a gap twice
# the take's, show the model where the curves miss most and tell nothing of the frames near a key, where the
# curves are close and a model on a foreign body often is not. So the ramp takes LONGEST_KEY_RAMP frames (two
# thirds of a second at the model's 30 fps) times the share of the curves' squared miss at the held-out keys
# that the model's share of its correction leaves, and at least SHORTEST_KEY_RAMP. Eased in over 2 frames
# everywhere, the rig benchmark's worst rows were 1.13x and 1.23x Bezier (a dance and a backflip keyed every 20
# frames, the model ahead on their held-out keys); over 20 frames everywhere 0.99x, but a Bandai-Namco walk on a
# Rigify rig, which the model gets all but right on its held-out keys, rose from 0.22x to 0.70x at k = 20
# (6, 10, 20 and 40 frames tried, 20 chosen on half of the clips that use the model; on the other half the worst
# row is then 1.00x). On its own body the model's corrections next to a key are what it learned, and easing them
# (over 2 frames) costs 14 % of BN2-KEYS' L2P at k = 5.
SHORTEST_KEY_RAMP = 2.0
LONGEST_KEY_RAMP = 20.0


def _ramp_frames(motion: Motion, known: np.ndarray, refills, refill_corrections, scale: float, bases):
    """(root, pose): the frames over which the model's corrections to the root and to the pose grow from the
    keys on another body, from how much its corrections, eased in over SHORTEST_KEY_RAMP frames, gain on
    the held-out keys (LONGEST_KEY_RAMP where none can be held out)."""
    eased = [
        ramped_from_the_keys(*change, refill.plan.take.known, scale, (SHORTEST_KEY_RAMP, SHORTEST_KEY_RAMP))
        for change, refill in zip(refill_corrections, refills, strict=True)
    ]
    evidence = _held_out_evidence(motion, known, refills, eased, 0.0, bases)
    if evidence is None:
        return LONGEST_KEY_RAMP, LONGEST_KEY_RAMP
    return tuple(
        float(np.clip(LONGEST_KEY_RAMP * left, SHORTEST_KEY_RAMP, LONGEST_KEY_RAMP))
        for left in (evidence.root_miss_left, evidence.pose_miss_left)
    )


def ramped_from_the_keys(step, turn, known, scale: float = 1.0, ramp_frames=(SHORTEST_KEY_RAMP, SHORTEST_KEY_RAMP)):
    """The root's step (T, 3) and each joint's turn (T, J, 4) scaled, per joint, by its distance in frames
    from its nearest key over ``ramp_frames`` (for the root's step, for the turns; of the model's rate,
    ``scale`` frames of the take's), up to 1."""
    root_frames, pose_frames = ramp_frames
    distance = _frames_to_nearest_key(known) / scale
    turn = rotations.axis_angle_to_quaternion(
        rotations.quaternion_to_axis_angle(turn) * np.minimum(1.0, distance / pose_frames)[..., None]
    )
    return step * np.minimum(1.0, distance[:, :1] / root_frames), turn


# The model may move the root off the keys' path by at most what the root moves between the keys around a
# frame, or this share of the body's size. (Bounding joints' turns so, by the turn between the keys, takes
# the swing out of a walk whose keys catch the legs at the same phase: BN2-MIB L2P 0.37x -> 0.49x at n = 15.)
ROOT_STEP_FLOOR = 0.05


def within_the_keys(step, turn, root_positions, local_quaternions, known, skeleton: Skeleton):
    """The model's root step shortened, frame by frame between keys, to the distance between the root's
    keys on either side of the frame, or ROOT_STEP_FLOOR of the body's size: the keys give the path, the
    model may reshape it but not invent travel the keys do not have (an in-place cycle stays in place)."""
    num_frames = len(known)
    previous, following = baselines._previous_and_next_keys(known[:, :1])
    previous, following = previous[:, 0], following[:, 0]
    before, after = np.clip(previous, 0, num_frames - 1), np.clip(following, 0, num_frames - 1)
    root_path = np.linalg.norm(root_positions[after] - root_positions[before], axis=-1)
    root_limit = np.maximum(root_path, ROOT_STEP_FLOOR * _body_size(skeleton))
    # beyond the outermost keys (a prediction) no key says where the root goes
    root_limit = np.where((previous >= 0) & (following < num_frames), root_limit, np.inf)
    length = np.linalg.norm(step, axis=-1)
    return step * np.minimum(1.0, root_limit / np.maximum(length, 1e-12))[:, None], turn


def _body_size(skeleton: Skeleton) -> float:
    """The longest chain of bones from the root to a joint at the end of one: a leg's length, about."""
    length = np.zeros(skeleton.num_joints)
    for joint in range(1, skeleton.num_joints):
        length[joint] = length[skeleton.parents[joint]] + np.linalg.norm(skeleton.offsets[joint])
    return float(length.max())


def _at_model_rate(model, take: _Guess, scale: float) -> _Guess:
    """The take's keys moved each to the nearest frame of the model's rate, the first guess made again there."""
    _check_gaps_fit(take.known, model.window_length, scale, model.skeleton.names)
    source = _keys_at_model_rate(take.known, scale)
    model_known = source >= 0
    model_times = np.arange(len(source)) * scale
    resampled_roots, resampled_quaternions = baselines.resample(take.roots, take.quaternions, model_times)
    model_roots = np.where(model_known[:, :1], take.roots[np.maximum(source[:, 0], 0)], resampled_roots)
    model_quaternions = np.where(
        model_known[..., None],
        take.quaternions[np.maximum(source, 0), np.arange(take.known.shape[1])],
        resampled_quaternions,
    )
    return _first_guess(model_roots, model_quaternions, model_known)


def _keys_at_model_rate(known: np.ndarray, scale: float) -> np.ndarray:
    """(model frames, J) per frame of the model's rate and joint, the take's key nearest to it in time
    (-1 where none): each key moves to the nearest frame of that rate; of the keys that round to one
    model frame, the nearest is written last, so it is the one that stays."""
    num_frames = len(known)
    model_frames = int(np.floor((num_frames - 1) / scale + 1e-9)) + 1
    nearest = np.clip(np.rint(np.arange(num_frames) / scale).astype(np.int64), 0, model_frames - 1)
    distance = np.abs(np.arange(num_frames) / scale - nearest)
    source = np.full((model_frames, known.shape[1]), -1)
    frames, joints = np.nonzero(known)
    farthest_first = np.argsort(-distance[frames], kind="stable")
    source[nearest[frames[farthest_first]], joints[farthest_first]] = frames[farthest_first]
    return source


def _frames_to_nearest_key(known: np.ndarray) -> np.ndarray:
    """(T, J) per frame and joint, the frames to the joint's nearest key (0 at a key, inf without any)."""
    previous, following = baselines._previous_and_next_keys(known)
    frame = np.arange(len(known))[:, None]
    after_previous = np.where(previous >= 0, frame - previous, np.inf)
    before_following = np.where(following < len(known), following - frame, np.inf)
    return np.minimum(after_previous, before_following)


def _correctable(known: np.ndarray, scale: float) -> np.ndarray:
    """(T, J) where the model may change the first guess: not at a key, and, at another frame rate than the
    model's, not in a gap shorter than a few of the model's frames, where the keys' own cubic is closer than
    a correction moved by up to half a frame with the keys (at 120 fps: 0.04 against 0.05 cm at keys every 5
    frames)."""
    if scale == 1.0:
        return ~known
    return ~known & (_gap_lengths_per_joint(known) >= SHORTEST_CORRECTED_GAP * scale)


def _gap_lengths_per_joint(known: np.ndarray) -> np.ndarray:
    """(T, J) the number of unknown frames in the gap each unknown frame lies in (between keys or beyond them)."""
    previous, following = baselines._previous_and_next_keys(known)
    return np.where(known, 0, following - previous - 1)


def _difference(guess_roots, guess_quaternions, filled_roots, filled_quaternions, known):
    """(root step, turn after the guess) from the guess to the filled motion, none at known frames."""
    turn = rotations.quaternion_multiply(rotations.quaternion_invert(guess_quaternions), filled_quaternions)
    turn = rotations.standardize_quaternion(turn)  # the short way, so that turns interpolate
    step = filled_roots - guess_roots
    return np.where(known[:, :1], 0.0, step), np.where(known[..., None], [1.0, 0.0, 0.0, 0.0], turn)


# Gaps of fewer frames than this (of the model's rate) keep the take's own cubic when the take is filled at
# the model's rate.
SHORTEST_CORRECTED_GAP = 3
# A held-out key tells about the model's fill only where leaving it out opens a real gap, in frames of the
# model's rate; and where the model beats the first guess there on a take of its own body, the weights lean
# towards it as if this many more frames of held-out keys had agreed with it (on its own data it is far better
# than the first guess, and a few held-out frames say little). On a body of other proportions (another rig)
# nothing speaks for it but the take's held-out keys: there it is often no better than the guess (the rig
# benchmark: with the prior, a 31-frame take of a stylised rig got 6.8x Bezier's error at keys every 5 frames).
SHORTEST_HELD_OUT_GAP = 3
PRIOR_HELD_OUT_FRAMES = 3.0
# A take's body is the model's where no joint lies further than this share of the body's size from where
# the model's skeleton puts it relative to its parent.
SAME_BODY_TOLERANCE = 0.02
# Held-out keys next to a kept one say little (both fills are close to it there): they count from this
# many of the model's frames away from the nearest kept key.
NEAREST_KEPT_KEY = 2
# The model's correction is clearly worse than none where, on at least FRAMES_TO_TELL held-out frames, it
# misses them by more than CLEAR_LOSS times the first guess's (squared) error; then nothing draws its share
# towards 1 (fewer frames tell too little: on Bandai-Namco-2's own 65-frame windows the model loses so on
# 3 held-out frames in a quarter of the windows it beats the guess on).
CLEAR_LOSS = 1.5
FRAMES_TO_TELL = 5
# On another body, the share of the model's correction is taken this many standard errors below what the
# held-out frames estimate: the take's own curves are what the animator has, and the model must show it beats them
# (with the curves as what it is weighed against, 1 left three rig benchmark rows at 1.001x-1.005x Bezier, 2 one
# at 1.001x, the mean over the 54 rows that use the model 0.815x -> 0.818x).
SURE_ERRORS = 2.0
# A change to the take larger than this times the first guess's error at the held-out keys is cut down to it;
# one smaller than SMALLEST_CHANGE times it leaves the take's own curves, in proportion from nothing at
# NOTHING_TO_ADD times it: a model with nothing to add would otherwise put its first guess in place of the
# curves (a wave on the model's own body, where it turns joints by 0.02 degrees: 1.10x Bezier's error at keys
# every 10 frames, the cubic guess's own; in proportion from no change, 1.004x on four rig variants; from 0.05,
# 1.000x, but a belly dance of another rig keyed every 5 frames rose from 0.86x to 0.97x).
LARGEST_CHANGE = 2.0
SMALLEST_CHANGE = 0.05
NOTHING_TO_ADD = 0.02
# Against the take's curves (what the animator has), a correction must take away at least this share of their
# squared miss at the held-out keys, told by FRAMES_TO_TELL of them or more, to be kept at all, and twice it to
# be kept whole: a gain smaller than that, in gaps twice the take's, is no sign of one in the take's own gaps.
# (The rig benchmark, a model averaged towards one fine-tuned on Bandai-Namco-1 and Human3.6M: a standing wave
# on the model's own body, its root moved by 0.05 % of the body's size for a 7 % gain at five held-out keys,
# 1.0035x Bezier's error at keys every 20 frames, a basketball take on another body 1.0004x for a 5.6 % gain;
# both 1.000x with this, the other rows' ratios at most 0.3 % higher (a Mixamo dance at k = 20) and up to 3.7 %
# lower, the third-party medians 0.788 / 0.959 / 1.000 -> 0.778 / 0.959 / 1.000. 0.1 is the one value tried;
# asked also where the model may correct no frame or fewer keys are held out, it took a 120 fps run keyed every
# 10 frames from its first guess to the curves, 0.46x -> 0.80x Bezier's, and an in-place run's helpful root step
# on 2-3 held-out keys away, 0.73x -> 1.00x at k = 20.)
SMALLEST_CLEAR_GAIN = 0.1
# Against the take's curves, a root whose held-out keys the first guess misses by less than this share of the
# body's size (a take standing in place: 0.3 % on a Bandai-Namco wave keyed every 20 frames) keeps its curves:
# whatever the model gains there is too small for a few held-out keys to tell from chance (that wave on a rig
# with twisted limb bones, its root corrected for a 16 % gain at five held-out keys: 1.0008x Bezier's error;
# the other rows whose root correction is kept miss by 1 % or more, the nearest a Mixamo take keyed every 5 frames).
SMALLEST_ROOT_MISS = 0.005


# Where the keys lie twice as close, the first guess misses the motion by a fraction of what it misses with
# every other key left out, and a model that knows the motion changes the pose by a like fraction of its change
# to the thinned take (this ratio of mean changes per frame: 0.18-0.48 on Bandai-Namco-2's walks and runs keyed
# every 5 and 10 frames, 0.22-0.35 on Bandai-Namco-1's walk-left, medians over test windows); one that changes it
# about as much either way invents motion rather than correcting the guess (0.90-1.00 on Bandai-Namco-2's waves
# and raised hands, 0.89-0.94 on Bandai-Namco-1's byebye, 0.53-0.61 on its kick: contents it was not trained on,
# where its fill was worse than the guess alone, root and pose). The model's weights go from whole at a ratio of
# PROPORTIONATE_CHANGE to none at UNCHANGED_BY_KEYS. Told only where the thinned take's gaps are at most
# PROPORTION_GAP frames of the model's rate: beyond, the guess's miss hardly grows with the gap (keyed every 20
# frames, the walks' ratio is about 0.75, the runs' 1.04). On another body the changes compared are the ones the
# fill makes, eased in from the keys (the model's own, before the easing, took four third-party rows of the rig
# benchmark back to Bezier's: a CMU dance at k = 20 0.80x -> 1.00x).
PROPORTIONATE_CHANGE = 0.55
UNCHANGED_BY_KEYS = 0.7
PROPORTION_GAP = 30


def _change_ratio(skeleton: Skeleton, known, pose_changes, refills, refill_corrections, scale: float):
    """The model's mean change to the pose per frame of the take that lacks a key (``pose_changes`` (T,), per
    frame of the take), over its mean change per such frame of the refills' thinned takes, on the frames the
    refills cover (None where a thinned take has a gap longer than PROPORTION_GAP frames of the model's rate,
    or where the model changes no pose there)."""
    take_changes, thinned_changes = [], []
    for refill, (_, refill_turns) in zip(refills, refill_corrections, strict=True):
        thinned = refill.plan.take
        if _gap_lengths(~thinned.known).max() > PROPORTION_GAP * scale:
            return None
        lacking = ~thinned.known.all(axis=1)
        corrected = rotations.quaternion_multiply(thinned.quaternions[lacking], refill_turns[lacking])
        thinned_changes.append(_pose_distances(skeleton, thinned.quaternions[lacking], corrected))
        take_changes.append(pose_changes[refill.frames][~known[refill.frames].all(axis=1)])
    thinned_change, take_change = (float(np.concatenate(changes).mean()) for changes in (thinned_changes, take_changes))
    return take_change / thinned_change if thinned_change > 1e-9 else None


def _proportion_weight(change_ratio: float | None) -> float:
    """1 up to PROPORTIONATE_CHANGE, falling to 0 at UNCHANGED_BY_KEYS (1 where the ratio cannot be told)."""
    if change_ratio is None:
        return 1.0
    return float(np.clip((UNCHANGED_BY_KEYS - change_ratio) / (UNCHANGED_BY_KEYS - PROPORTIONATE_CHANGE), 0.0, 1.0))


def held_out_keys(known: np.ndarray, longest_gap: float, first: int = 1) -> np.ndarray:
    """(T,) every other keyed frame between the first and the last (a keyed frame: every joint
    known), from the ``first``-th (1: the first inner one; 2: the ones between those), where leaving it
    out leaves a gap of at most ``longest_gap`` frames."""
    keyed = np.flatnonzero(known.all(axis=1))
    held_out = np.zeros(len(known), dtype=bool)
    triples = zip(keyed[first - 1 : -2 : 2], keyed[first:-1:2], keyed[first + 1 :: 2], strict=True)
    for previous, frame, following in triples:
        held_out[frame] = following - previous - 1 <= longest_gap
    return held_out


@dataclass(frozen=True)
class HeldOutEvidence:
    """How the model did on keys held out of the take, for the root's position and for the pose (every
    joint's position relative to the root): the share of the way from the take's curves through the keys
    left (or, without curves, from the first guess) to the model's fill that came closest to the held-out
    keys, and how far the first guess was from them (mean per frame)."""

    root_share: float
    pose_share: float
    root_guess_error: float
    pose_guess_error: float
    # the share of the squared miss at the held-out keys of what the model is weighed against that is left
    # with the share of its correction (1: it gains nothing)
    root_miss_left: float
    pose_miss_left: float
    # whether the held-out keys lie as far from the keys kept around them as half the take's longest gap
    # (every other key of evenly spaced keys: twice that), so that the guess's error there bounds its error
    # anywhere in the take's own gaps
    bounds_the_gaps: bool
    frames: int  # held-out keyed frames

    def root_weight(self, mean_change: float) -> float:
        return self._capped(self.root_share, self.root_guess_error, mean_change)

    def pose_weight(self, mean_change: float) -> float:
        return self._capped(self.pose_share, self.pose_guess_error, mean_change)

    def _capped(self, share: float, guess_error: float, mean_change: float) -> float:
        """``share``, at most what keeps the model's mean change to the take within LARGEST_CHANGE times the
        first guess's error at the held-out keys (a correction far beyond what the guess can be wrong by is
        the model's invention, not the motion's), and scaled down where the change is below SMALLEST_CHANGE
        times that error, to nothing at NOTHING_TO_ADD times it (the model adds next to nothing: the take
        keeps its curves)."""
        if not self.bounds_the_gaps or not guess_error:
            return share
        if mean_change > LARGEST_CHANGE * guess_error:
            return min(share, LARGEST_CHANGE * guess_error / mean_change)
        small = (mean_change / guess_error - NOTHING_TO_ADD) / (SMALLEST_CHANGE - NOTHING_TO_ADD)
        return share * float(np.clip(small, 0.0, 1.0))


def _clear_gain_weight(miss_left: float) -> float:
    """0 where the correction takes away less than SMALLEST_CLEAR_GAIN of the miss (1 - ``miss_left``), rising
    to 1 at twice that."""
    return float(np.clip((1.0 - miss_left - SMALLEST_CLEAR_GAIN) / SMALLEST_CLEAR_GAIN, 0.0, 1.0))


@dataclass(frozen=True)
class _HeldOutRefill:
    """Part of a take with every other key left out, to be filled again: its frames, the keys left out,
    each frame's distance from the nearest kept key, and the windows that fill the thinned part."""

    frames: slice
    held_out: np.ndarray  # (n,)
    distance: np.ndarray  # (n,)
    plan: _WindowPlan


def held_out_evidence(
    model: MotionModel, motion: Motion, known: np.ndarray, scale: float, progress: Progress | None = None
) -> HeldOutEvidence | None:
    """The model's fill of the take with every other key left out, scored on those keys (None where no
    key can be left out); a long take only in a few windows spread over it (:func:`evidence_spans`)."""
    refills = _held_out_refills(model, motion, known, scale)
    corrections = _corrections(model, [refill.plan for refill in refills], scale, progress)
    return _held_out_evidence(motion, known, refills, corrections, _prior_frames(model, motion))


def _prior_frames(model: MotionModel, motion: Motion) -> float:
    """PRIOR_HELD_OUT_FRAMES on a take of the model's own body, none on another (a rig of other proportions).
    The root's offset places the body, not its proportions (Bandai-Namco's files differ in it by metres)."""
    offsets, model_offsets = motion.skeleton.offsets[1:], model.skeleton.offsets[1:]
    distance = np.linalg.norm(offsets - model_offsets, axis=-1).max()
    return PRIOR_HELD_OUT_FRAMES if distance <= SAME_BODY_TOLERANCE * _body_size(model.skeleton) else 0.0


def _held_out_refills(model, motion: Motion, known: np.ndarray, scale: float) -> list[_HeldOutRefill]:
    """The parts of the take (:func:`evidence_spans`) with keys that can be left out, planned for refilling."""
    refills = []
    another_body = not _prior_frames(model, motion)
    for frames, held_out, distance in _held_out_sets(known, model.window_length, scale, another_body):
        thinned = known[frames] & ~held_out[:, None]
        take = _first_guess(motion.root_positions[frames], motion.local_quaternions[frames], thinned, scale)
        try:
            plan = _plan_windows(model, take, scale)
        except FillError:  # a joint's own gap, with the keys around it held out, that no window holds
            continue
        refills.append(_HeldOutRefill(frames, held_out, distance, plan))
    return refills


# In a gap of at most this many frames of the model's rate the first guess is closer to the motion than the
# curves Blender draws through the keys (auto-clamped handles flatten at every key that is a channel's
# extreme; the guess runs on through it), so there it is what the model is weighed against and what is left
# where the model is not trusted. The rig benchmark, the guess alone over Bezier's error: in gaps of up to 5
# of the model's frames (keys every 5 frames at 24 to 120 fps, every 10 at 60 fps and more, every 20 at
# 120 fps) at most 1.002x on 71 rows, median 0.76x; in gaps of 9 (every 10 frames at 30 fps) up to 1.10x
# (a Bandai-Namco wave, whose keys catch the hands at rest). Not in a joint's first and last gap, where the
# curves' flat handles at the outermost keys fit a take that starts and ends at rest, as mocap takes do
# (there the guess, whose slope at such a key is the gap's own, misses by more: a wave's first gap 3.0x
# Bezier's error at keys every 10 frames, a Quaternius walk's 1.27x; with those gaps guessed too, four rows
# went above Bezier's, at most 1.002x, each in a last gap of one to five frames), unless the take's own keys say
# otherwise (:func:`guessed_ends`; session 32, the rig benchmark with the root-motion bone fix of the same session:
# 17 rows moved by more than 0.5 %, 16 down, a 20-frame Mixamo run keyed every 5 frames 0.96x -> 0.77x Bezier's,
# a HumanIK run at k = 20 0.79x -> 0.48x, one up, a Mixamo idle 0.768x -> 0.775x, none above Bezier's; guessed
# whenever short, three rows went to 1.0007x-1.002x and the Bandai-Namco wave's eight from 0.83x to 0.86x at
# k = 5). On Bandai-Namco-1's test
# split, which that benchmark does not hold, alike (BN1-KEYS, scripts/bench_by_content.py's first-guess rows
# weighted by their windows): the guess 0.47 L2P against Bezier's 0.54 at keys every 5 frames, 1.54 against
# 1.53 at every 10. Leaning the curves towards the guess in longer gaps as far as the held-out keys show the
# guess closer (session 25, their least-squares share two standard errors below the estimate, root and pose) made
# eight rows worse and mended none: the held-out keys lie in gaps twice the take's, where the guess and the curves
# rank otherwise (a Bandai-Namco wave at 60 fps keyed every 20 frames, the guess ahead at its held-out keys,
# 1.00x -> 1.04x Bezier's; on Rigify 1.03x and 1.05x at every 10; a Mixamo belly dance 1.025x at every 20).
# Without evidence (session 26, keys every 10 and 20 frames): half the guess in those gaps took the third-party
# median at k = 10 from 0.96x to 0.87x but the Bandai-Namco wave and its variants to 1.01x-1.03x; the guess kept
# within a quarter of the turn between the gap's keys from the curves, 0.85x, the wave 1.03x-1.06x. Per take, the
# guess in every inner gap where, with every other key held out, it misses them by less than 0.8x the curves' miss
# (session 32): the third-party median at k = 10 0.868x -> 0.829x, but the Bandai-Namco wave on Rigify's FK and IK
# controls 1.03x and 1.04x at k = 10 (at its held-out keys the guess's miss 0.61x the curves'). Nor the root alone
# (session 33): its guess in every inner gap, the rotations as here, took the third-party medians at k = 10 / 20 to
# 0.829x / 0.971x but ten of their rows above Bezier's (a Quaternius walk 1.047x at k = 10, a Mixamo idle 1.044x at
# k = 20), and the root's held-out ranking foretold neither those nor the gains. The held-out keys rank the guess
# against the curves as the take's own gaps do on 30 of 41 third-party rows (rank correlation 0.65 over their
# ratios), on 48 of 76 rows with the Bandai-Namco variants (0.23: on Rigify the wave's held-out keys favour the guess,
# 0.51x-0.61x the curves' miss, where its own gaps do not, 1.00x-1.08x). Even choosing per row the best of the
# guess, the curves and linear keys after the fact leaves the third-party median at k = 10 at 0.785x: what is left
# to gain there is the model's.
LONGEST_GUESSED_GAP = 5


def guessed_ends(motion: Motion, known: np.ndarray, curves: Curves, scale: float) -> tuple[bool, bool]:
    """(first, last): whether the take's first (last) gaps take the first guess too, where short enough
    (:func:`_curves_or_the_guess`): where, with the take's second (second to last) keyed frame left out, the
    guess comes closer to it than the curves through the keys left (the mean distance of the joints). A take
    that starts from rest is what the curves' flat handles fit; one cut from the middle of a motion (a game
    cycle, a clip of a longer take) runs on through its first key, as the guess does."""
    keyed = np.flatnonzero(known.all(axis=1))
    if len(keyed) < 3:
        return False, False

    def joints_at(frame: int, roots: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
        window = slice(frame, frame + 1)
        return forward_kinematics_quaternion(quaternions[window], roots[window], motion.skeleton)[1][0]

    fits = []
    for held_out in (keyed[1], keyed[-2]):
        thinned = known.copy()
        thinned[held_out] = False
        guess = baselines.first_guess(motion.root_positions, motion.local_quaternions, thinned, scale)
        drawn = curves.through(slice(None), thinned)
        truth = joints_at(held_out, motion.root_positions, motion.local_quaternions)
        guess_miss, curves_miss = (
            np.linalg.norm(joints_at(held_out, *fill) - truth, axis=-1).mean()
            for fill in (guess, (drawn.root_positions, drawn.local_quaternions))
        )
        fits.append(bool(guess_miss < curves_miss))
    return fits[0], fits[1]


def _curves_or_the_guess(known: np.ndarray, scale: float, curves, guess, ends=(False, False)):
    """(roots, quaternions): the curves', the guess's in gaps of at most LONGEST_GUESSED_GAP model frames
    between a joint's inner keys (per joint; the root's by the root joint's gaps), and in its first (last)
    gap too where ``ends`` says so (:func:`guessed_ends`)."""
    previous, following = baselines._previous_and_next_keys(known)
    after_first = (previous > following[0]) | (ends[0] & (previous >= 0))  # following[0]: each joint's first key
    before_last = (following < previous[-1]) | (ends[1] & (following < len(known)))
    guessed = ~known & after_first & before_last & (_gap_lengths_per_joint(known) <= LONGEST_GUESSED_GAP * scale)
    (curve_roots, curve_quaternions), (guess_roots, guess_quaternions) = curves, guess
    return (
        np.where(guessed[:, :1], guess_roots, curve_roots),
        np.where(guessed[..., None], guess_quaternions, curve_quaternions),
    )


def _bases_at_held_out_keys(refills, curves: Curves | None, scale: float, ends=(False, False)):
    """Per refill, at the keys it left out, what the model is weighed against (:func:`_curves_or_the_guess`
    of the take's curves through the keys it kept and its first guess): (roots (N, 3), quaternions (N, J,
    4)); None without curves (the first guess is what the model is weighed against)."""
    if curves is None:
        return None
    bases = []
    for refill in refills:
        thinned, guess = curves.through(refill.frames, refill.plan.take.known), refill.plan.take
        roots, quaternions = _curves_or_the_guess(
            guess.known,
            scale,
            (thinned.root_positions, thinned.local_quaternions),
            (guess.roots, guess.quaternions),
            ends,
        )
        bases.append((roots[refill.held_out], quaternions[refill.held_out]))
    return bases


def _held_out_evidence(motion: Motion, known: np.ndarray, refills, corrections, prior_frames: float, bases=None):
    """The evidence of the refills' corrections; ``bases`` (:func:`_bases_at_held_out_keys`) what they are
    weighed against, the first guess where None."""
    if not refills:
        return None
    parts = [
        _held_out_errors(motion, refill, correction, None if bases is None else bases[index])
        for index, (refill, correction) in enumerate(zip(refills, corrections, strict=True))
    ]
    root_error, root_correction, root_miss, pose_error, pose_correction, pose_miss, distance = (
        np.concatenate(values) for values in zip(*parts, strict=True)
    )
    root_share = _least_squares_share(root_error, root_correction, len(distance), prior_frames)
    pose_share = _least_squares_share(pose_error, pose_correction, len(distance), prior_frames)
    return HeldOutEvidence(
        root_share=root_share,
        pose_share=pose_share,
        root_guess_error=float(np.linalg.norm(root_miss, axis=-1).mean()),
        pose_guess_error=float(np.linalg.norm(pose_miss, axis=(-2, -1)).mean()),
        root_miss_left=_miss_left(root_error, root_correction, root_share),
        pose_miss_left=_miss_left(pose_error, pose_correction, pose_share),
        bounds_the_gaps=bool(np.median(distance) >= _gap_lengths(~known).max() / 2),
        frames=len(distance),
    )


# A take longer than this many windows is refilled with keys held out in this many windows spread over it.
EVIDENCE_WINDOWS = 6


def evidence_spans(num_frames: int, span: int) -> list[slice]:
    """The parts of a take refilled with keys held out: the whole take where it fits EVIDENCE_WINDOWS
    windows of ``span`` frames, else that many single windows spread evenly over it (so that the evidence
    costs a few windows however long the take is)."""
    if num_frames <= EVIDENCE_WINDOWS * span:
        return [slice(0, num_frames)]
    starts = np.rint(np.linspace(0, num_frames - span, EVIDENCE_WINDOWS)).astype(np.int64)
    return [slice(int(start), int(start) + span) for start in starts]


def _held_out_sets(known: np.ndarray, window: int, scale: float, another_body: bool):
    """(frames, held out (n,), each frame's distance from the nearest kept key (n,)) per part of the take
    (:func:`evidence_spans`) with keys to hold out. Every other key is held out; on another body, where
    fewer than FRAMES_TO_TELL of them would leave the take its curves, also, in a second refill, the keys
    between them (a 70-frame run keyed every 10 frames: 6 instead of 3), so that a short take is told (the
    rig benchmark: a Bandai-Namco run on Rigify's FK controls at k = 10 from its curves' 1.00x Bezier's error to
    0.33x; holding out both halves of every take on another body took a CMU walk at k = 20 from 0.61x to 0.67x)."""
    spans = evidence_spans(len(known), _window_span(window, scale))
    sets = [(frames, *_held_out_frames(known[frames], window, scale)) for frames in spans]
    if another_body and sum(held_out.sum() for _, held_out, _ in sets) < FRAMES_TO_TELL:
        sets += [(frames, *_held_out_frames(known[frames], window, scale, first=2)) for frames in spans]
    return [(frames, held_out, distance) for frames, held_out, distance in sets if held_out.any()]


def _held_out_frames(known: np.ndarray, window: int, scale: float, first: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(T,) the keys held out (:func:`held_out_keys` from the ``first``-th) where leaving them out opens a
    real gap, not next to a kept key, and (T,) each frame's distance from the nearest kept key."""
    held_out = held_out_keys(known, (window - 2) * scale, first)
    gaps = _gap_lengths(~known | held_out[:, None])
    distance = _frames_to_nearest_key((known & ~held_out[:, None]).all(axis=1, keepdims=True))[:, 0]
    held_out &= (gaps >= SHORTEST_HELD_OUT_GAP * scale) & (distance >= NEAREST_KEPT_KEY * scale)
    return held_out, distance


def _held_out_errors(motion: Motion, refill: _HeldOutRefill, correction, base):
    """At the keys a refill left out, for the root (N, 3) and the pose (N, J, 3): the miss of what the
    model's fill is weighed against (``base``, the curves through the keys left as (roots, quaternions) there,
    or, where None, the first guess), the way from that to the model's fill, and the first guess's miss; and
    each key's distance from the nearest kept key."""
    step, turns = correction
    held_out, guess = refill.held_out, refill.plan.take
    true_roots = motion.root_positions[refill.frames][held_out]
    true_quaternions = motion.local_quaternions[refill.frames][held_out]
    guess_roots, guess_quaternions = guess.roots[held_out], guess.quaternions[held_out]
    model_roots = guess_roots + step[held_out]
    model_quaternions = rotations.quaternion_multiply(guess_quaternions, turns[held_out])
    base_roots, base_quaternions = (guess_roots, guess_quaternions) if base is None else base
    poses = _pose(
        motion.skeleton, np.concatenate([guess_quaternions, true_quaternions, model_quaternions, base_quaternions])
    )
    guess_pose, true_pose, model_pose, base_pose = np.split(poses, 4)
    return (
        true_roots - base_roots,
        model_roots - base_roots,
        true_roots - guess_roots,
        true_pose - base_pose,
        model_pose - base_pose,
        true_pose - guess_pose,
        refill.distance[held_out],
    )


def _pose(skeleton: Skeleton, local_quaternions: np.ndarray) -> np.ndarray:
    """Joint positions relative to the root (N, J, 3)."""
    return forward_kinematics_quaternion(local_quaternions, np.zeros((len(local_quaternions), 3)), skeleton)[1]


def _pose_distances(skeleton: Skeleton, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) per frame, the distance between two poses' joint positions relative to the root."""
    return np.linalg.norm(_pose(skeleton, a) - _pose(skeleton, b), axis=(-2, -1))


def _least_squares_share(error: np.ndarray, correction: np.ndarray, num_frames: int, prior_frames: float) -> float:
    """argmin over w in [0, 1] of |error - w correction|^2 over the held-out frames (the first axis): the
    share of the correction that brings the guess closest to the truth, drawn towards 1 as if
    ``prior_frames`` more frames had agreed with it, unless the whole correction is clearly worse than none
    (CLEAR_LOSS, FRAMES_TO_TELL). Without a prior (a body other than the model's own) the share is what the
    frames make sure of: SURE_ERRORS standard errors below the estimate (frames disagreeing with each other
    say little), and none at all from fewer than FRAMES_TO_TELL frames; the take keeps its curves."""
    if not prior_frames and num_frames < FRAMES_TO_TELL:
        return 0.0
    power = float((correction * correction).sum())
    if power < 1e-12:
        return 1.0
    alignment = float((error * correction).sum())
    if prior_frames:
        guess_loss = float((error * error).sum())
        model_loss = guess_loss - 2.0 * alignment + power  # |error - correction|^2
        clear_loss = num_frames >= FRAMES_TO_TELL and model_loss > CLEAR_LOSS * guess_loss
        prior = 0.0 if clear_loss else prior_frames / num_frames * power
        return float(np.clip((alignment + prior) / (power + prior), 0.0, 1.0))
    share = alignment / power
    # each frame's part in the estimate's error (the sandwich estimate, frames as the independent units)
    per_frame = (correction * (error - share * correction)).reshape(len(error), -1).sum(axis=1)
    standard_error = float(np.sqrt((per_frame * per_frame).sum())) / power
    return float(np.clip(share - SURE_ERRORS * standard_error, 0.0, 1.0))


def _miss_left(error: np.ndarray, correction: np.ndarray, share: float) -> float:
    """|error - share correction|^2 / |error|^2 (1 where there is no error to miss)."""
    miss = float((error * error).sum())
    return float(((error - share * correction) ** 2).sum()) / miss if miss > 1e-12 else 1.0


def _gap_lengths(unknown: np.ndarray) -> np.ndarray:
    """(T,) the length of the run of frames with any unknown joint that each frame lies in (0 outside)."""
    return _gap_lengths_per_joint(~unknown.any(axis=1, keepdims=True))[:, 0]


def _window_starts(known: np.ndarray, window: int) -> np.ndarray:
    """Windows every half window (each frame in two, blended), and one centred on each gap between two
    keys that no such window holds whole but one window could, so that how long a gap may be does not
    depend on where it lies."""
    num_frames = len(known)
    if num_frames <= window:
        return np.array([0])
    last_start = num_frames - window
    stride = max(1, window // 2)
    regular = np.unique(np.append(np.arange(0, last_start + 1, stride), last_start))
    previous_key, next_key = baselines._previous_and_next_keys(known)
    gaps = np.unique(np.stack([previous_key[~known], next_key[~known]], axis=-1), axis=0)
    inside = (gaps[:, 0] >= 0) & (gaps[:, 1] < num_frames) & (gaps[:, 1] - gaps[:, 0] <= window - 1)
    gaps = gaps[inside]
    # the last regular window starting at or before the gap's first key holds it if it reaches its last key
    holder = regular[np.searchsorted(regular, gaps[:, 0], side="right") - 1]
    unheld = gaps[holder + window - 1 < gaps[:, 1]]
    centred = (unheld.sum(axis=1) - (window - 1)) // 2
    return np.unique(np.concatenate([regular, np.clip(centred, 0, last_start)]))


def _plan_windows(model: MotionModel, take: _Guess, scale: float) -> _WindowPlan:
    """The windows that fill ``take`` at the model's rate; FillError where a gap fits none."""
    window, num_joints = model.window_length, take.known.shape[1]
    at_model_rate = take if scale == 1.0 else _at_model_rate(model, take, scale)
    known = at_model_rate.known
    num_frames = len(known)
    starts = _window_starts(known, window)

    # Short clips are padded to one whole window with unknown frames, thrown away afterwards. The first guess
    # the model corrects is made over the whole (padded) clip, so a window whose gap runs past its edge still
    # sees the key beyond it through the guess, and the padding holds the guess beyond the last keys, as the
    # hidden tail of a training window does.
    padded = at_model_rate
    pad = max(num_frames, window) - num_frames
    if pad:
        padded = _first_guess(
            np.concatenate([at_model_rate.roots, np.repeat(at_model_rate.roots[-1:], pad, axis=0)]),
            np.concatenate([at_model_rate.quaternions, np.repeat(at_model_rate.quaternions[-1:], pad, axis=0)]),
            np.concatenate([known, np.zeros((pad, num_joints), dtype=bool)]),
        )

    # A window helps a frame only if it also holds the keys around it.
    previous_key, next_key = baselines._previous_and_next_keys(known)
    frames = starts[:, None] + np.arange(window)  # (N, W)
    inside = np.minimum(frames, num_frames - 1)
    previous_key, next_key = previous_key[inside], next_key[inside]  # (N, W, J)
    holds_keys = (
        ((previous_key < 0) | (previous_key >= starts[:, None, None]))
        & ((next_key >= num_frames) | (next_key < (starts + window)[:, None, None]))
        & (frames < num_frames)[..., None]
    )
    windows_holding = np.zeros((len(padded.known), num_joints), dtype=np.int64)
    np.add.at(windows_holding, frames, holds_keys)
    uncovered = ~known & (windows_holding[:num_frames] == 0)
    if uncovered.any():
        frame, joint = np.argwhere(uncovered)[0]
        raise FillError(_gap_message(known, frame, joint, model.skeleton.names[joint], window))
    return _WindowPlan(take, at_model_rate, padded, starts, holds_keys)


def _fill_windows(model: MotionModel, plans: list[_WindowPlan], progress=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The model over each planned take in its overlapping windows, blended: (roots, quaternions) at the
    model's rate; the windows of all the takes go through the model together, WINDOWS_PER_BATCH at a time."""
    window = model.window_length
    # inside the windows that hold the keys around a frame, trust each one's centre most
    position_in_window = np.arange(window)
    taper = np.minimum(position_in_window + 1, window - position_in_window).astype(np.float64)
    sums = []
    for plan in plans:
        padded_frames, num_joints = plan.padded.known.shape
        sums.append(
            (
                np.zeros((padded_frames, num_joints)),
                np.zeros((padded_frames, 3)),
                np.zeros((padded_frames, num_joints, 4)),
            )
        )
    queue = [(plan, number, k) for number, plan in enumerate(plans) for k in range(len(plan.starts))]
    for batch in range(0, len(queue), WINDOWS_PER_BATCH):
        members = queue[batch : batch + WINDOWS_PER_BATCH]
        spans = [slice(plan.starts[k], plan.starts[k] + window) for plan, _, k in members]
        window_roots = np.stack([plan.padded.roots[span] for (plan, _, _), span in zip(members, spans, strict=True)])
        window_quaternions = np.stack(
            [plan.padded.quaternions[span] for (plan, _, _), span in zip(members, spans, strict=True)]
        )
        window_known = np.stack([plan.padded.known[span] for (plan, _, _), span in zip(members, spans, strict=True)])
        offset, turn = framing.canonical_transform(
            window_roots, window_quaternions[..., 0, :], min(REFERENCE_FRAME, window - 1)
        )
        canonical_roots, canonical_root_rotations = framing.apply_transform(
            window_roots, window_quaternions[..., 0, :], offset, turn
        )
        canonical_quaternions = window_quaternions.copy()
        canonical_quaternions[..., 0, :] = canonical_root_rotations
        roots, quaternions = model.complete(canonical_roots, canonical_quaternions, window_known)
        if progress is not None:
            progress(len(members))
        roots, root_rotations = framing.undo_transform(roots, quaternions[..., 0, :], offset, turn)
        quaternions[..., 0, :] = root_rotations
        for (plan, number, k), span, window_quaternion, filled_roots, filled_quaternions in zip(
            members, spans, window_quaternions, roots, quaternions, strict=True
        ):
            weight_sum, root_sum, quaternion_sum = sums[number]
            weight = plan.holds_keys[k] * taper[:, None]
            aligned = np.where(
                (filled_quaternions * window_quaternion).sum(-1, keepdims=True) < 0,
                -filled_quaternions,
                filled_quaternions,
            )
            weight_sum[span] += weight
            quaternion_sum[span] += weight[..., None] * aligned
            root_sum[span] += weight[:, :1] * filled_roots

    filled = []
    for plan, (weight_sum, root_sum, quaternion_sum) in zip(plans, sums, strict=True):
        num_frames = len(plan.at_model_rate.known)
        weight_sum = np.maximum(weight_sum[:num_frames], 1e-12)
        filled_roots = root_sum[:num_frames] / weight_sum[:, :1]
        filled_quaternions = rotations.normalize_quaternion(quaternion_sum[:num_frames] / weight_sum[..., None])
        filled.append((filled_roots, filled_quaternions))
    return filled


def _gap_message(known, frame, joint, joint_name, window, between_limit=None, outside_limit=None) -> str:
    """Why the gap around ``frame`` of ``joint`` cannot be filled; the limits are in the take's frames
    (by default those of a take at the model's rate)."""
    between_limit = window - 2 if between_limit is None else between_limit
    outside_limit = window - 1 if outside_limit is None else outside_limit
    keyed = np.flatnonzero(known[:, joint])
    before = keyed[keyed < frame]
    after = keyed[keyed > frame]
    first = before[-1] + 1 if len(before) else 0
    last = after[0] - 1 if len(after) else len(known) - 1
    length = last - first + 1
    if not len(after):
        where = "after the last key"
    elif not len(before):
        where = f"before the first key (frame {last + 1})"
    else:
        where = f"between keys at frames {first - 1} and {last + 1}"
    return (
        f"the gap of {length} frames {where} on joint {joint_name} does not fit the model's window of {window} frames "
        f"(at most {between_limit} frames between two keys, {outside_limit} before the first or after the last); "
        "key a pose inside it"
    )


def _check_gaps_fit(known: np.ndarray, window: int, scale: float, names) -> None:
    """Refuses, in the take's frames, a gap that would not fit the model's window once the take is at the
    model's rate (each key may move by half a frame of that rate, so a frame of it is kept spare)."""
    between_limit = int(np.floor((window - 2) * scale)) - 1
    outside_limit = int(np.floor((window - 2) * scale))
    previous, following = baselines._previous_and_next_keys(known)
    num_frames = len(known)
    inside = (previous >= 0) & (following < num_frames)
    too_long = ~known & np.where(
        inside,
        following - previous - 1 > between_limit,
        np.where(previous >= 0, np.arange(num_frames)[:, None] - previous > outside_limit, following > outside_limit),
    )
    if too_long.any():
        frame, joint = np.argwhere(too_long)[0]
        raise FillError(_gap_message(known, frame, joint, names[joint], window, between_limit, outside_limit))
