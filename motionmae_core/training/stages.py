"""Training in three stages: the phase module, pre-training, fine-tuning.

1. ``pae``: the periodic autoencoder learns phase features from the training
   set's motion curves; it is frozen from then on.
2. ``pretrain``: MotionMAE rebuilds windows under unstructured space-time
   masking (every token hidden with probability 0.5).
3. ``finetune``: the same network under the masks it meets at inference:
   in-betweening, an animator's sparse keys and prediction, mixed
   (``--masks mixture``, the shipped model), or prediction alone
   (``--masks prediction``: 10 frames known, the H36M-PRED model).

Every window is first prepared as the engine prepares it at inference
(:meth:`MotionMAE.prepare`): its unknown values replaced by the first guess
(a cubic curve between its keys, damped extrapolation beyond them), then put
in the canonical frame of that guess, so neither the model's input nor the
framing holds anything hidden.

Data: a folder of BVH files (Bandai-Namco-2 or LAFAN1 names; every 20th
train file held out for validation), a clip pack of its train split
(``motionmae pack``: one file to copy to a training machine) or, with
``--dataset h36m``, Human3.6M (train S1, S6, S7, S8, S9; validation S11;
25 Hz; pre-train with ``--window 35`` for H36M-PRED's 10 + 25 frames).

Every stage is a function here and a command of ``python -m
motionmae_core.training`` (and of ``motionmae train`` once
:func:`add_training_commands` has added it). A stage stops at ``steps`` or
after ``minutes`` of optimisation, whichever comes first, with the learning
rate warmed up and then decayed linearly to zero over that budget; it writes
``<out>/<stage>.pt`` every ``checkpoint_every`` steps and at the end, and
``--resume`` continues from there. The same command runs on the CPU, on CUDA
when present, and data-parallel under ``torchrun --nproc_per_node=N`` (DDP,
gloo on the CPU): every process draws its own batches, so the batch size is
per process; only rank 0 writes checkpoints and logs.

The shipped ``small`` model, on 2 CPU cores (about 90 minutes in all; ``scripts/train_small.sh``)::

    python -m motionmae_core.training pae --data DIR --out runs/small --minutes 3
    python -m motionmae_core.training pretrain --data DIR --out runs/small --phase runs/small/pae.pt --minutes 20
    python -m motionmae_core.training finetune --data DIR --out runs/small --init runs/small/pretrain.pt --minutes 65

Our choices where docs/method.md leaves room: windows are 65 frames in both
pre-training and fine-tuning (the paper pre-trains on 64), so one temporal
embedding matches the 65-frame evaluation windows; the peak learning rate is
1e-3 rather than the paper's 1e-4 (in 150-step trials of the small model 1e-3
beat both 1e-4 and 3e-3; at 2e-3 the 65-minute fine-tuning's loss rose over
its first 600 steps), warmed up over 200 steps; batches are drawn at
random with replacement, seeded per step and process, so a resumed run draws
what the uninterrupted run would have. Training windows start every 2 frames
(Human3.6M: at both 25 Hz phases of the 50 Hz files), and where the skeleton
is mirror-symmetric (Human3.6M's) half of each batch is mirrored. Besides
docs/method.md's losses an L1 on the frame-to-frame steps of the completed motion
keeps short gaps from jittering, and the phase loss weighs 0.1. The losses skip
an in-betweening window's frames after its target, the padding an engine adds
to a short clip and throws away (about half its hidden tokens; leaving them out
took 4-11 % off BN2-MIB and BN2-KEYS L2P and added 3-14 % to prediction error).
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import torch
import torch.distributed

from ..data import augmentation
from ..model import masking, rotations_torch
from ..model.checkpoint import (
    checkpoint_config,
    checkpoint_skeleton,
    load_checkpoint,
    model_from_checkpoint,
    phase_model_from_checkpoint,
    save_checkpoint,
)
from ..model.config import model_config
from ..model.kinematics_torch import forward_kinematics
from ..model.motionmae import MotionMAE
from ..model.phase import PeriodicAutoencoder, curve_statistics
from ..motion.retarget import natural_pose
from ..motion.skeleton import Skeleton
from .data import TrainingData, WindowData, curve_windows, curves_of, feature_statistics, load_training_data
from .loop import (
    STAGE_DEFAULTS,
    VALIDATION_CHUNK,
    VALIDATION_SEED,
    VALIDATION_TRANSITIONS,
    PhaseLoss,
    Run,
    StageLoss,
    TrainingConfig,
    begin_run,
    optimise,
    training_record,
)
from .processes import start_processes, stop_processes


# ----- stage 1: the phase module -----
def train_phase_module(
    data_dir,
    out_dir,
    size: str = "small",
    settings: TrainingConfig = STAGE_DEFAULTS["pae"],
    dataset: str | None = None,
    resume: bool = False,
) -> dict:
    """Trains the periodic autoencoder on the motion curves of the train split; writes
    ``<out_dir>/pae.pt``. Returns the last log record."""
    processes = start_processes()
    run, checkpoint = begin_run("pae", out_dir, settings, processes, resume)
    config = model_config(size) if checkpoint is None else checkpoint_config(checkpoint, run.checkpoint_path)
    data = load_training_data(
        data_dir, config.window_length, settings.window_offset, dataset, processes.is_main, settings.faster
    )
    curves = curves_of(data.skeleton, data.train).to(processes.device)
    validation_curves = curves_of(data.skeleton, data.validation).to(processes.device)

    if checkpoint is None:
        phase_model = PeriodicAutoencoder(data.skeleton.num_joints, config.phase)
        phase_model.set_statistics(*curve_statistics(curves))
    else:
        phase_model = phase_model_from_checkpoint(checkpoint, run.checkpoint_path)
    phase_model.to(processes.device)
    window = config.phase.window
    fixed_windows = curve_windows(validation_curves, window, 1024, torch.Generator().manual_seed(VALIDATION_SEED))

    def draw_batch(generator):
        return (curve_windows(curves, window, settings.batch_size, generator),)

    @torch.no_grad()
    def validate():
        return {"validation_reconstruction": float(phase_model.reconstruction_loss(fixed_windows))}

    def save(step, seconds, optimizer, windows_per_second):
        training = training_record(run, data, step, seconds, windows_per_second, {"size": size})
        save_checkpoint(
            run.checkpoint_path, config, data.skeleton, training, phase_model=phase_model, optimizer=optimizer
        )

    try:
        return optimise(run, PhaseLoss(phase_model), draw_batch, {}, validate, save)
    finally:
        stop_processes()


# ----- stages 2 and 3: MotionMAE -----
def _validation_masks(masks: str, batch: int, frames: int, joints: int) -> tuple[torch.Tensor, torch.Tensor]:
    return masking.STAGE_MASKS[masks](batch, frames, joints, generator=torch.Generator().manual_seed(VALIDATION_SEED))


def validation_tasks(frames: int) -> dict[str, tuple]:
    """Name -> (known mask function, the frames scored) of the L2P checks run at each validation:
    in-betweening at the transitions that fit the window, and prediction after 10 known frames."""
    tasks = {}
    for transition in VALIDATION_TRANSITIONS:
        if masking.CONTEXT_FRAMES + transition < frames:
            mask = functools.partial(masking.inbetweening_mask, transition_lengths=(transition, transition))
            tasks[f"l2p_{transition}"] = (mask, slice(masking.CONTEXT_FRAMES, masking.CONTEXT_FRAMES + transition))
    tasks["l2p_prediction"] = (masking.first_frames_known, slice(masking.CONTEXT_FRAMES, frames))
    return tasks


def _l2p(model: MotionMAE, positions: torch.Tensor, target: torch.Tensor, frames: slice) -> torch.Tensor:
    """Mean over windows and frames of the L2 norm over J * 3 of normalised global positions."""
    difference = model.normalise_positions(positions[:, frames]) - model.normalise_positions(target[:, frames])
    return difference.flatten(2).norm(dim=-1).mean()


@torch.no_grad()
def validate_model(model: MotionMAE, phase_model, validation: WindowData, masks: str) -> dict[str, float]:
    """Losses under the stage's masks (fixed), and L2P of the model and of its first guess
    (interpolation; holding the last pose, for prediction) on :func:`validation_tasks`, in chunks
    of windows (one large batch is slower on a CPU)."""
    was_training = model.training
    model.eval()
    count, frames, joints = validation.local_quaternions.shape[:3]
    device = validation.root_positions.device
    stage_known, stage_scored = (mask.to(device) for mask in _validation_masks(masks, count, frames, joints))
    tasks = validation_tasks(frames)
    sums = {}

    def add(name, value, windows):
        sums[name] = sums.get(name, 0.0) + float(value) * windows

    for start in range(0, count, VALIDATION_CHUNK):
        part = slice(start, start + VALIDATION_CHUNK)
        root, quaternions = validation.root_positions[part], validation.local_quaternions[part]
        windows = root.shape[0]
        losses = model.losses(root, quaternions, stage_known[part], phase_model, stage_scored[part])
        for name, value in losses.items():
            add(f"validation_{name}", value, windows)
        for name, (mask, frames_scored) in tasks.items():
            known = mask(windows, frames, joints).to(device)
            (guess_root, guess_quaternions), (root_truth, quaternions_truth) = model.prepare(root, quaternions, known)
            target = model.motion_features(root_truth, quaternions_truth)[1]
            guess_6d, guess_positions = model.motion_features(guess_root, guess_quaternions)
            output = model(guess_root, guess_6d, guess_positions, known)
            matrices = rotations_torch.rotation_6d_to_matrix(output.rotation_6d)
            _, positions = forward_kinematics(matrices, output.root_positions, model.parents, model.offsets)
            add(name, _l2p(model, positions, target, frames_scored), windows)
            add(f"{name}_first_guess", _l2p(model, guess_positions, target, frames_scored), windows)
    result = {name: value / count for name, value in sums.items()}
    for name in tasks:
        result[f"{name}_vs_first_guess"] = result[name] / max(result.pop(f"{name}_first_guess"), 1e-12)
    model.train(was_training)
    return result


def _train_model(
    masks: str,
    run: Run,
    data: TrainingData,
    model: MotionMAE,
    phase_model: PeriodicAutoencoder | None,
    extra: dict,
) -> dict:
    settings, processes = run.settings, run.processes
    model.to(processes.device)
    if phase_model is not None:
        phase_model.to(processes.device).eval().requires_grad_(False)
    train, validation = data.train.to(processes.device), data.validation.to(processes.device)
    frames, joints = model.window_length, data.skeleton.num_joints
    draw_mask = masking.STAGE_MASKS[masks]
    symmetry = augmentation.mirror_symmetry(data.skeleton, natural_pose(data.skeleton))
    # Human3.6M's prediction model learns from mirror images only (its recipe predates the rest)
    augment = replace(augmentation.NO_AUGMENTATION, mirror=0.5) if data.is_h36m else augmentation.Augmentation()

    def draw_batch(generator):
        index = torch.randint(len(train), (settings.batch_size,), generator=generator).to(processes.device)
        known, scored = (
            mask.to(processes.device) for mask in draw_mask(settings.batch_size, frames, joints, generator=generator)
        )
        root, quaternions = train.root_positions[index], train.local_quaternions[index]
        root, quaternions = augmentation.augment_batch(root, quaternions, augment, symmetry, generator, data.skeleton)
        return root, quaternions, known, scored

    def validate():
        return validate_model(model, phase_model, validation, masks)

    def save(step, seconds, optimizer, windows_per_second):
        training = training_record(run, data, step, seconds, windows_per_second, extra)
        save_checkpoint(
            run.checkpoint_path, model.config, data.skeleton, training, model, phase_model, optimizer=optimizer
        )

    weights = {"phase": settings.phase_weight}
    return optimise(run, StageLoss(model, phase_model), draw_batch, weights, validate, save)


def _check_same_skeleton(skeleton: Skeleton, data: TrainingData, path) -> None:
    if skeleton.names != data.skeleton.names or not np.allclose(skeleton.offsets[1:], data.skeleton.offsets[1:]):
        raise ValueError(f"{path} was trained on another skeleton than the data's")


def pretrain(
    data_dir,
    out_dir,
    phase_checkpoint=None,
    size: str = "small",
    decoder: str | None = None,
    attention: str | None = None,
    window: int | None = None,
    settings: TrainingConfig = STAGE_DEFAULTS["pretrain"],
    dataset: str | None = None,
    resume: bool = False,
) -> dict:
    """Pre-trains MotionMAE under unstructured masking; writes ``<out_dir>/pretrain.pt``. The
    phase module (from the ``pae`` stage's checkpoint) is needed for the "+P" decoders; ``window``
    (frames) changes the size's window length."""
    processes = start_processes()
    run, checkpoint = begin_run("pretrain", out_dir, settings, processes, resume)
    try:
        if checkpoint is not None:
            model = model_from_checkpoint(checkpoint, run.checkpoint_path)
            phase_model = phase_model_from_checkpoint(checkpoint, run.checkpoint_path) if checkpoint["phase"] else None
            extra = {key: checkpoint["training"].get(key) for key in ("size", "phase_checkpoint")}
            data = load_training_data(
                data_dir, model.window_length, settings.window_offset, dataset, processes.is_main, settings.faster
            )
            _check_same_skeleton(model.skeleton, data, run.checkpoint_path)
            return _train_model("pretrain", run, data, model, phase_model, extra)

        settings_given = (("decoder", decoder), ("attention", attention), ("window_length", window))
        changes = {key: value for key, value in settings_given if value}
        config = model_config(size, **changes)
        phase_model = None
        if config.uses_phase:
            if phase_checkpoint is None:
                raise ValueError(f"decoder {config.decoder} needs the phase module: the pae stage's checkpoint")
            phase_source = load_checkpoint(phase_checkpoint)
            phase_model = phase_model_from_checkpoint(phase_source, phase_checkpoint)
            config = replace(config, phase=phase_model.config)
        data = load_training_data(
            data_dir, config.window_length, settings.window_offset, dataset, processes.is_main, settings.faster
        )
        if phase_model is not None:
            _check_same_skeleton(checkpoint_skeleton(phase_source, phase_checkpoint), data, phase_checkpoint)
        config = replace(config, frame_rate=data.description["frame_rate"])
        model = MotionMAE(config, data.skeleton, feature_statistics(data.skeleton, data.train))
        extra = {"size": size, "phase_checkpoint": None if phase_model is None else str(phase_checkpoint)}
        return _train_model("pretrain", run, data, model, phase_model, extra)
    finally:
        stop_processes()


def finetune(
    data_dir,
    out_dir,
    init_checkpoint,
    masks: str = "mixture",
    settings: TrainingConfig = STAGE_DEFAULTS["finetune"],
    dataset: str | None = None,
    resume: bool = False,
) -> dict:
    """Fine-tunes a pre-trained MotionMAE (``init_checkpoint``) under ``masks``: the ``mixture`` of
    in-betweening, keyframe and prediction masks (the model to ship), or ``prediction`` (10 frames
    known, the rest hidden); writes ``<out_dir>/finetune.pt``."""
    processes = start_processes()
    run, checkpoint = begin_run("finetune", out_dir, settings, processes, resume)
    try:
        if checkpoint is None:
            source, path, init = load_checkpoint(init_checkpoint), init_checkpoint, str(init_checkpoint)
        else:
            source, path, init = checkpoint, run.checkpoint_path, checkpoint["training"].get("init_checkpoint")
        model = model_from_checkpoint(source, path)
        phase_model = phase_model_from_checkpoint(source, path) if source["phase"] else None
        data = load_training_data(
            data_dir, model.window_length, settings.window_offset, dataset, processes.is_main, settings.faster
        )
        _check_same_skeleton(model.skeleton, data, path)
        if model.config.frame_rate is None:  # a model written before the frame rate was recorded
            model.config = replace(model.config, frame_rate=data.description["frame_rate"])
        if checkpoint is not None:
            masks = checkpoint["training"].get("masks", masks)
        extra = {"size": source["training"].get("size"), "init_checkpoint": init, "masks": masks}
        return _train_model(masks, run, data, model, phase_model, extra)
    finally:
        stop_processes()
