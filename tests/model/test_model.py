"""The model: masks, shapes of every decoder, known values kept, the phase module, overfitting a clip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmae_core.model import MotionMAE, PeriodicAutoencoder, masking, model_config, preparation, rotations_torch
from motionmae_core.model.config import DECODERS, ModelConfig, PhaseConfig
from motionmae_core.model.motionmae import FeatureStatistics
from motionmae_core.model.phase import motion_curves
from motionmae_core.motion import baselines, framing
from motionmae_core.motion.skeleton import Skeleton

# the Bandai-Namco-2 hierarchy (21 joints once the static root is folded)
PARENTS = [-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19]
FRAMES = 65


def make_skeleton() -> Skeleton:
    offsets = np.random.default_rng(0).normal(size=(len(PARENTS), 3)) * 10.0
    return Skeleton([f"joint{j}" for j in range(len(PARENTS))], np.array(PARENTS), offsets)


def smooth_motion(batch: int, frames: int = FRAMES, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Walk-like synthetic windows: a drifting root and joints swinging at their own rates."""
    generator = torch.Generator().manual_seed(seed)
    joints = len(PARENTS)
    time_axis = torch.arange(frames, dtype=torch.float32)[None, :, None, None]
    rate = 0.05 + 0.1 * torch.rand(batch, 1, joints, 3, generator=generator)
    phase = 6.28 * torch.rand(batch, 1, joints, 3, generator=generator)
    axis_angle = 0.4 * torch.sin(rate * time_axis + phase)
    quaternions = rotations_torch.axis_angle_to_quaternion(axis_angle)
    velocity = torch.randn(batch, 1, 3, generator=generator) * torch.tensor([2.0, 0.0, 2.0])
    root = torch.tensor([0.0, 90.0, 0.0]) + velocity * torch.arange(frames, dtype=torch.float32)[None, :, None]
    return root, quaternions


def make_model(decoder: str = "K+P", **changes) -> tuple[MotionMAE, PeriodicAutoencoder]:
    torch.manual_seed(0)
    config = model_config("tiny", decoder=decoder, **changes)
    skeleton = make_skeleton()
    model = MotionMAE(config, skeleton)
    root, quaternions = smooth_motion(8, config.window_length)
    rotation_6d, positions = model.motion_features(root, quaternions)
    model.set_statistics(FeatureStatistics.of([(positions, rotation_6d)]))
    # untrained, the decoder's last layers are zero and the model returns its first guess; tests
    # that compare computations need every layer to do something
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.02 * torch.randn(parameter.shape))
    phase_model = PeriodicAutoencoder(skeleton.num_joints, config.phase).requires_grad_(False)
    return model, phase_model


# ----- masks -----
def test_random_mask_hides_about_the_ratio_and_is_seeded():
    known = masking.random_mask(64, FRAMES, 21, ratio=0.5, generator=torch.Generator().manual_seed(1))
    again = masking.random_mask(64, FRAMES, 21, ratio=0.5, generator=torch.Generator().manual_seed(1))
    assert known.shape == (64, FRAMES, 21) and known.dtype == torch.bool
    assert torch.equal(known, again)
    assert abs(known.float().mean().item() - 0.5) < 0.01
    assert abs(masking.random_mask(64, FRAMES, 21, ratio=0.8).float().mean().item() - 0.2) < 0.01


def test_inbetweening_mask_is_context_transition_target():
    known = masking.inbetweening_mask(500, FRAMES, 21, generator=torch.Generator().manual_seed(2))
    assert known.shape == (500, FRAMES, 21)
    per_frame = known.any(-1)
    assert torch.equal(per_frame[..., None].expand_as(known), known)  # whole frames only
    assert per_frame[:, :10].all()
    after_context = per_frame[:, 10:]
    assert (after_context.sum(1) == 1).all()  # exactly the target
    transition = after_context.float().argmax(1)
    assert transition.min() == 5 and transition.max() == 45
    assert len(torch.unique(transition)) == 41


def test_inbetweening_mask_fits_short_windows_and_rejects_too_short_ones():
    known = masking.inbetweening_mask(50, 20, 3)
    assert (known.any(-1)[:, 10:].float().argmax(1) <= 9).all()
    with pytest.raises(ValueError, match="too short"):
        masking.inbetweening_mask(1, 15, 3)


def test_prediction_mask_knows_a_past_prefix():
    known = masking.prediction_mask(300, FRAMES, 21, generator=torch.Generator().manual_seed(3))
    per_frame = known[..., 0]
    assert torch.equal(per_frame[..., None].expand_as(known), known)
    past = per_frame.sum(1)
    frame = torch.arange(FRAMES)
    assert torch.equal(per_frame, frame < past[:, None])
    assert past.min() == 5 and past.max() == 50


def test_keyframe_mask_keys_first_last_and_uneven_gaps_with_partial_keys():
    known = masking.keyframe_mask(400, FRAMES, 21, generator=torch.Generator().manual_seed(4))
    keyed_frames = known.any(-1)
    assert keyed_frames[:, 0].all() and keyed_frames[:, -1].all()
    gaps = set()
    for window in keyed_frames:
        gaps.update(torch.diff(window.nonzero()[:, 0]).tolist())
    assert min(gaps) >= 1 and max(gaps) <= 31  # 1.5 x the widest spacing, rounded
    assert len(gaps) > 20  # uneven spacing, not one k per window
    partial = keyed_frames & ~known.all(-1)
    assert 0.15 < partial.sum() / keyed_frames.sum() < 0.45  # about 30% of keys are partial
    some_joints = known[partial].float().mean()
    assert 0.4 < some_joints < 0.6


def test_finetune_mask_mixes_every_pattern_and_scores_all_but_inbetweening_padding():
    known, scored = masking.finetune_mask(300, FRAMES, 21, generator=torch.Generator().manual_seed(5))
    per_frame = known.any(-1)
    last_keyed = per_frame[:, -1]  # only keyframe masks key the last frame
    prefix = (per_frame == (torch.arange(FRAMES) < per_frame.sum(1, keepdim=True))).all(1)
    one_target = per_frame[:, :10].all(1) & (per_frame[:, 10:].sum(1) == 1)
    kinds = {"inbetweening": one_target & ~last_keyed, "keyframes": last_keyed, "prediction": prefix & ~last_keyed}
    assert torch.all(kinds["inbetweening"] | kinds["keyframes"] | kinds["prediction"])
    for name, probability in masking.FINETUNE_MIXTURE.items():
        assert abs(kinds[name].float().mean().item() - probability) < 0.1

    inbetweening = kinds["inbetweening"]
    assert scored[~inbetweening].all()  # keys and prediction: every token counts
    target = 10 + per_frame[inbetweening, 10:].int().argmax(1)
    expected = torch.arange(FRAMES) <= target[:, None]
    assert torch.equal(scored[inbetweening], expected[..., None].expand(-1, -1, 21))


def test_unscored_tokens_do_not_reach_the_losses():
    model, _ = make_model("K")
    root, quaternions = smooth_motion(2)
    known = masking.inbetweening_mask(2, FRAMES, 21, (15, 15))
    scored = masking.up_to_last_key(known)
    losses = model.losses(root, quaternions, known, scored=scored)
    # other motion after the target changes nothing that is scored
    changed = quaternions.clone()
    changed[:, 30:] = rotations_torch.axis_angle_to_quaternion(torch.full_like(quaternions[:, 30:, :, :3], 0.7))
    changed_losses = model.losses(root, changed, known, scored=scored)
    for name, value in losses.items():
        torch.testing.assert_close(changed_losses[name], value)
    assert model.losses(root, changed, known)["fk"] != model.losses(root, quaternions, known)["fk"]


# ----- the network -----
@pytest.mark.parametrize("decoder", DECODERS)
def test_every_decoder_gives_shapes_losses_and_gradients(decoder):
    model, phase_model = make_model(decoder)
    root, quaternions = smooth_motion(3)
    known, _ = masking.finetune_mask(3, FRAMES, 21)
    rotation_6d, positions = model.motion_features(root, quaternions)
    output = model(root, rotation_6d, positions, known)
    assert output.positions.shape == (3, FRAMES, 21, 3)
    assert output.rotation_6d.shape == (3, FRAMES, 21, 6)
    assert output.root_positions.shape == (3, FRAMES, 3)
    assert (output.fk_positions is not None) == decoder.startswith("K")

    losses = model.losses(root, quaternions, known, phase_model)
    expected = {"position", "rotation", "velocity"} | ({"fk"} if "K" in decoder else set())
    expected |= {"phase"} if "P" in decoder else set()
    assert set(losses) == expected
    sum(losses.values()).backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())
    assert all(p.grad is None for p in phase_model.parameters())  # frozen


def test_phase_decoders_need_the_phase_module():
    model, _ = make_model("K+P")
    root, quaternions = smooth_motion(1)
    with pytest.raises(ValueError, match="phase module"):
        model.losses(root, quaternions, masking.random_mask(1, FRAMES, 21))


def test_joint_attention_runs_and_differs_from_divided():
    joint, _ = make_model("K", attention="joint")
    divided, _ = make_model("K")
    root, quaternions = smooth_motion(2)
    known = masking.random_mask(2, FRAMES, 21)
    rotation_6d, positions = joint.motion_features(root, quaternions)
    out_joint = joint(root, rotation_6d, positions, known)
    out_divided = divided(root, rotation_6d, positions, known)
    assert out_joint.positions.shape == out_divided.positions.shape
    assert not torch.allclose(out_joint.positions, out_divided.positions)


def test_config_validates_and_round_trips():
    config = model_config("small", decoder="B+P", attention="joint")
    assert ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="decoder"):
        model_config("tiny", decoder="X")
    with pytest.raises(ValueError, match="attention"):
        model_config("tiny", attention="axial")
    with pytest.raises(ValueError, match="odd"):
        PhaseConfig(window=30)
    with pytest.raises(ValueError, match="unknown model size"):
        model_config("huge")


def test_hidden_ground_truth_never_reaches_the_model():
    """The first guess and the canonical frame come from the keys alone: the ground truth at hidden
    tokens is only ever a target."""
    model, _ = make_model("K")
    root, quaternions = smooth_motion(2)
    known, _ = masking.finetune_mask(2, FRAMES, 21, generator=torch.Generator().manual_seed(4))
    other_root, other_quaternions = smooth_motion(2, seed=9)
    noisy_root = torch.where(known[..., :1], root, other_root + 50)
    noisy_quaternions = torch.where(known[..., None], quaternions, other_quaternions)
    clean, clean_6d, _ = model.reconstruct(root, quaternions, known)
    noisy, noisy_6d, _ = model.reconstruct(noisy_root, noisy_quaternions, known)
    assert torch.equal(clean.rotation_6d, noisy.rotation_6d)
    assert torch.equal(clean.root_positions, noisy.root_positions)
    assert not torch.allclose(clean_6d, noisy_6d)  # the targets did differ


def test_an_untrained_model_returns_its_first_guess():
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny", decoder="K"), make_skeleton())
    root, quaternions = smooth_motion(2)
    known = masking.inbetweening_mask(2, FRAMES, 21, generator=torch.Generator().manual_seed(5))
    (guess_root, guess_quaternions), _ = model.prepare(root, quaternions, known)
    output = model(guess_root, *model.motion_features(guess_root, guess_quaternions), known)
    guess_6d = rotations_torch.quaternion_to_rotation_6d(guess_quaternions)
    assert torch.allclose(output.rotation_6d, guess_6d, atol=1e-6)
    assert torch.allclose(output.root_positions, guess_root, atol=1e-5)


def test_training_prepares_windows_as_the_engine_does():
    """preparation (torch, training) == baselines + framing (numpy, the engine), also for partial keys,
    single keys and the extrapolation beyond the outermost keys."""
    root, quaternions = smooth_motion(3)
    known = masking.keyframe_mask(3, FRAMES, 21, generator=torch.Generator().manual_seed(6))
    known[0, :, 3] = False  # a joint never keyed keeps what it has
    known[1, :, 4] = False
    known[1, 30, 4] = True  # one key: held
    known[2] = False
    known[2, 20:30] = True  # prediction both ways
    guess_root, guess_quaternions = preparation.first_guess(root.double(), quaternions.double(), known)
    expected_root, expected_quaternions = baselines.first_guess(
        root.double().numpy(), quaternions.double().numpy(), known.numpy()
    )
    assert np.allclose(guess_root.numpy(), expected_root, atol=1e-9)
    assert np.allclose(guess_quaternions.numpy(), expected_quaternions, atol=1e-9)

    offset, turn = preparation.canonical_transform(guess_root, guess_quaternions[:, :, 0], 9)
    expected_offset, expected_turn = framing.canonical_transform(expected_root, expected_quaternions[..., 0, :], 9)
    assert np.allclose(offset.numpy(), expected_offset) and np.allclose(turn.numpy(), expected_turn)
    framed_root, framed_quaternions = preparation.apply_transform(guess_root, guess_quaternions, offset, turn)
    expected_root, expected_root_rotations = framing.apply_transform(
        expected_root, expected_quaternions[..., 0, :], expected_offset, expected_turn
    )
    assert np.allclose(framed_root.numpy(), expected_root, atol=1e-9)
    assert np.allclose(framed_quaternions[:, :, 0].numpy(), expected_root_rotations, atol=1e-12)
    assert torch.equal(framed_quaternions[:, :, 1:], guess_quaternions[:, :, 1:])


def test_positions_fixed_needs_the_joint_and_all_its_ancestors():
    model, _ = make_model("K")
    known = torch.ones(1, 1, 21, dtype=torch.bool)
    known[0, 0, 6] = False  # UpperArm_L: itself and LowerArm_L, Hand_L below it lose their positions
    fixed = model.positions_fixed(known)[0, 0]
    assert torch.equal((~fixed).nonzero()[:, 0], torch.tensor([6, 7, 8]))
    known[0, 0, 6], known[0, 0, 0] = True, False  # the root: nothing is fixed any more
    assert not model.positions_fixed(known).any()


def test_complete_keeps_known_values_and_returns_numpy_for_numpy():
    model, _ = make_model("K+P")
    root, quaternions = smooth_motion(2)
    root = root.double().numpy()
    quaternions = quaternions.double().numpy()
    known = masking.finetune_mask(2, FRAMES, 21, generator=torch.Generator().manual_seed(0))[0].numpy()
    known[0, 30, [3, 7, 12]] = True  # partial keys
    filled_root, filled = model.complete(root, quaternions, known)
    assert isinstance(filled, np.ndarray) and filled.dtype == np.float64 and filled.shape == quaternions.shape
    assert filled_root.dtype == np.float64 and filled_root.shape == root.shape
    assert np.array_equal(filled[known], quaternions[known])
    assert np.array_equal(filled_root[known[..., 0]], root[known[..., 0]])
    assert not np.allclose(filled[~known], quaternions[~known])
    np.testing.assert_allclose(np.linalg.norm(filled, axis=-1), 1.0, atol=1e-5)
    # the hemisphere of the given values, so that keys interpolate the short way
    assert ((filled * quaternions).sum(-1) >= 0).all()


def test_complete_on_torch_and_shorter_windows():
    model, _ = make_model("B")
    root, quaternions = smooth_motion(1, frames=40)
    known = masking.prediction_mask(1, 40, 21)
    filled_root, filled = model.complete(root, quaternions, known)
    assert isinstance(filled, torch.Tensor) and filled.shape == (1, 40, 21, 4)
    assert torch.equal(filled[known], quaternions[known])
    assert torch.equal(filled_root[known[..., 0]], root[known[..., 0]])


def test_complete_rejects_bad_shapes_and_long_windows():
    model, _ = make_model("K")
    root, quaternions = smooth_motion(1, frames=FRAMES + 1)
    known = torch.ones(1, FRAMES + 1, 21, dtype=torch.bool)
    with pytest.raises(ValueError, match="longer than the model's 65"):
        model.complete(root, quaternions, known)
    with pytest.raises(ValueError, match="complete\\(\\) wants"):
        model.complete(root[:, :10], quaternions[:, :10, :5], known[:, :10])


# ----- the phase module -----
def test_motion_curves_do_not_depend_on_heading():
    model, phase_model = make_model("K+P")
    root, quaternions = smooth_motion(2)
    turn = rotations_torch.axis_angle_to_quaternion(torch.tensor([0.0, 1.1, 0.0]))
    turned_quaternions = quaternions.clone()
    turned_quaternions[..., 0, :] = rotations_torch.quaternion_multiply(turn, quaternions[..., 0, :])
    turned_root = rotations_torch.quaternion_apply(turn.expand(*root.shape[:-1], 4), root)
    turned_root = turned_root + torch.tensor([50.0, 0.0, -20.0])
    curves = []
    for r, q in ((root, quaternions), (turned_root, turned_quaternions)):
        matrices = rotations_torch.quaternion_to_matrix(q)
        _, positions = model.motion_features(r, q)
        curves.append(motion_curves(positions, matrices[..., 0, :, :]))
    assert curves[0].shape == (2, FRAMES - 1, 63)
    torch.testing.assert_close(curves[0], curves[1], atol=1e-3, rtol=1e-4)
    features = phase_model.motion_phase_features(positions, matrices[..., 0, :, :])
    assert features.shape == (2, FRAMES - phase_model.config.window, 2 * phase_model.config.channels)
    every_other = phase_model.motion_phase_features(positions, matrices[..., 0, :, :], every=2)
    torch.testing.assert_close(every_other, features[:, ::2])


def test_spectral_parameters_of_a_sine_are_its_amplitude_frequency_and_bias():
    phase_model = PeriodicAutoencoder(2, PhaseConfig(channels=1, window=31))
    frame = torch.arange(31, dtype=torch.float32)
    latent = (0.7 * torch.sin(2 * torch.pi * (4 / 31) * frame + 0.3) + 0.2)[None, None]
    amplitude, frequency, bias = phase_model.spectral_parameters(latent)
    torch.testing.assert_close(amplitude, torch.tensor([[0.7]]), atol=1e-4, rtol=0)
    torch.testing.assert_close(frequency, torch.tensor([[4 / 31]]), atol=1e-5, rtol=0)
    torch.testing.assert_close(bias, torch.tensor([[0.2]]), atol=1e-5, rtol=0)


def test_phase_module_decodes_its_periodic_curves_back_to_the_input_size():
    phase_model = PeriodicAutoencoder(21, PhaseConfig(channels=3, window=15))
    windows = torch.randn(4, 63, 15)
    parameters = phase_model.encode(phase_model.normalise(windows))
    assert parameters.amplitude.shape == parameters.shift.shape == (4, 3)
    assert ((parameters.shift >= -0.5) & (parameters.shift <= 0.5)).all()  # cycles
    assert parameters.features().shape == (4, 6)
    assert phase_model.decode(parameters).shape == windows.shape
    assert phase_model.reconstruction_loss(windows).ndim == 0


# ----- training signal -----
@pytest.mark.slow
def test_tiny_model_overfits_one_clip():
    """Under fresh long-transition masks every step (where the first guess, close to interpolation
    there, is far off), the loss on one clip falls tenfold within 1,500 steps."""
    model, _ = make_model("K")
    root, quaternions = smooth_motion(1)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    generator = torch.Generator().manual_seed(0)
    history = []
    for _ in range(1500):
        known = masking.inbetweening_mask(1, FRAMES, 21, (35, 45), generator=generator)
        total = sum(model.losses(root, quaternions, known).values())
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        history.append(total.item())
        if np.mean(history[-20:]) < 0.1 * np.mean(history[:20]):
            break
    assert np.mean(history[-20:]) < 0.1 * np.mean(history[:20]), (history[:5], history[-5:])


def test_the_engine_fills_a_long_clip_with_the_model():
    from motionmae_core.motion import engine
    from motionmae_core.motion.skeleton import Motion

    model, _ = make_model("K+P")
    root, quaternions = smooth_motion(1, frames=150)
    motion = Motion(model.skeleton, root[0].double().numpy(), quaternions[0].double().numpy(), 1 / 30, "synthetic")
    known = np.zeros((150, 21), dtype=bool)
    known[::12] = True
    known[-1] = True
    known[40, :5] = True  # a partial key
    filled = engine.fill_motion(motion, known, model)
    assert np.array_equal(filled.local_quaternions[known], motion.local_quaternions[known])
    assert np.array_equal(filled.root_positions[known[:, 0]], motion.root_positions[known[:, 0]])
    assert np.isfinite(filled.local_quaternions).all() and np.isfinite(filled.root_positions).all()
    np.testing.assert_allclose(np.linalg.norm(filled.local_quaternions, axis=-1), 1.0, atol=1e-6)
