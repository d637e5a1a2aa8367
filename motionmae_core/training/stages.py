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
import json
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import click
import numpy as np
import torch
import torch.distributed
from torch import nn
from tqdm import tqdm

from ..data import augmentation, windows
from ..evaluation import prediction
from ..model import masking, rotations_torch
from ..model.checkpoint import (
    checkpoint_config,
    checkpoint_skeleton,
    load_checkpoint,
    model_from_checkpoint,
    phase_model_from_checkpoint,
    save_checkpoint,
)
from ..model.config import DECODERS, MODEL_SIZES, model_config
from ..model.kinematics_torch import forward_kinematics
from ..model.motionmae import FeatureStatistics, MotionMAE
from ..model.phase import PeriodicAutoencoder, curve_statistics, motion_curves
from ..motion.retarget import natural_pose
from ..motion.skeleton import Skeleton

VALIDATION_FILE_STRIDE = 20  # every 20th file of the train split is held out for validation
VALIDATION_WINDOWS = 256
VALIDATION_CHUNK = 32
VALIDATION_TRANSITIONS = (15, 30)
VALIDATION_SEED = 1234  # the validation masks and windows are the same in every run
LOG_EVERY = 50
PROGRESS_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}{postfix}"


@dataclass(frozen=True)
class TrainingConfig:
    steps: int = 100_000
    minutes: float | None = None  # wall-clock budget of the optimisation (data loading comes on top)
    batch_size: int = 16  # per process
    learning_rate: float = 1e-3
    warmup_steps: int = 200
    # frames between the starts of training windows: 2 gives five times the distinct windows of 10
    # (at 10, an H36M model fitted its 14,800 windows while its S11 validation error stood still)
    window_offset: int = 2
    checkpoint_every: int = 500
    validate_every: int = 500
    # the other losses weigh 1; at 1 the phase loss was the largest term of early fine-tuning
    # (0.8 against 0.3 for FK) and the decoder ablation's +P models were the worst on short gaps
    phase_weight: float = 0.1
    seed: int = 0


STAGE_DEFAULTS = {
    "pae": TrainingConfig(batch_size=64, warmup_steps=100, window_offset=20),
    "pretrain": TrainingConfig(),
    "finetune": TrainingConfig(),
}


# ----- processes and devices -----
@dataclass(frozen=True)
class Processes:
    """This process's place in a (possibly one-process) data-parallel run."""

    rank: int
    world_size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def largest(self, value: float) -> float:
        """The largest of ``value`` over all processes, so that they stop at the same step."""
        if self.world_size == 1:
            return value
        tensor = torch.tensor([value], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(tensor, op=torch.distributed.ReduceOp.MAX)
        return float(tensor.item())


def start_processes() -> Processes:
    """Joins the process group that torchrun describes in RANK / WORLD_SIZE / LOCAL_RANK, if any."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world_size > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Processes(rank, world_size, device)


def stop_processes() -> None:
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


# ----- data -----
@dataclass
class WindowData:
    """Training windows as float32 tensors on one device."""

    root_positions: torch.Tensor  # (N, W, 3)
    local_quaternions: torch.Tensor  # (N, W, J, 4)

    def __len__(self) -> int:
        return self.root_positions.shape[0]

    def subset(self, index) -> WindowData:
        return WindowData(self.root_positions[index], self.local_quaternions[index])

    def to(self, device) -> WindowData:
        return WindowData(self.root_positions.to(device), self.local_quaternions.to(device))


@dataclass
class TrainingData:
    skeleton: Skeleton
    train: WindowData
    validation: WindowData
    description: dict  # where the data came from, for the checkpoint

    @property
    def is_h36m(self) -> bool:
        return self.description["dataset"] == H36M


H36M = "h36m"  # Human3.6M exponential maps (h3.6m/dataset): the H36M-PRED skeleton and splits
TRAINING_DATASETS = (*windows.DATASETS, H36M)


def load_training_data(
    data_dir, window: int, offset: int, dataset: str | None = None, progress: bool = True
) -> TrainingData:
    """The train split of ``data_dir`` in windows: a BVH folder (or several, on one skeleton: a sequence
    of folders) with every 20th file of each held out for validation, or (``dataset="h36m"``)
    Human3.6M's train subjects with S11 for validation."""
    if dataset == H36M:
        train = prediction.load_h36m_windows(
            data_dir, prediction.TRAIN_SUBJECTS, window, offset, phases=prediction.TRAINING_PHASES
        )
        kept_apart = prediction.load_h36m_windows(data_dir, prediction.VALIDATION_SUBJECTS, window, offset)
        validation_files = "subject " + ", ".join(prediction.VALIDATION_SUBJECTS)
        skeleton = train.skeleton
        root_positions = np.concatenate([train.root_positions, kept_apart.root_positions]).astype(np.float32)
        local_quaternions = np.concatenate([train.local_quaternions, kept_apart.local_quaternions]).astype(np.float32)
        held_out = np.arange(len(root_positions)) >= len(train)
        data_dirs, datasets = [data_dir], [H36M]
        frame_rate = float(prediction.FRAME_RATE_HZ)
    else:
        data_dirs = [data_dir] if isinstance(data_dir, str | os.PathLike) else list(data_dir)
        parts = [
            windows.load_windows(folder, "train", window, offset, dataset=dataset, progress=progress)
            for folder in data_dirs
        ]
        skeleton = parts[0].skeleton
        for folder, part in zip(data_dirs[1:], parts[1:], strict=True):
            windows.check_same_skeleton(skeleton, part.skeleton, str(folder), str(data_dirs[0]))
        # float32 part by part: the float64 windows of all folders at once would need twice the memory
        root_positions = np.concatenate([part.root_positions.astype(np.float32) for part in parts])
        local_quaternions = np.concatenate([part.local_quaternions.astype(np.float32) for part in parts])
        held_out = np.concatenate([part.file_index % VALIDATION_FILE_STRIDE == 0 for part in parts])
        datasets = [dataset or windows.dataset_of(folder) for folder in data_dirs]
        validation_files = f"every {VALIDATION_FILE_STRIDE}th train file"
        frame_rate = round(1.0 / parts[0].frame_time, 3)
        del parts
    if held_out.all() or not held_out.any():
        raise ValueError(f"{data_dir}: too few train files to hold some out for validation")
    all_windows = WindowData(torch.from_numpy(root_positions), torch.from_numpy(local_quaternions))
    validation = np.flatnonzero(held_out)
    validation = validation[np.linspace(0, len(validation) - 1, min(VALIDATION_WINDOWS, len(validation))).astype(int)]
    description = {
        "data_dir": ", ".join(str(Path(folder).resolve()) for folder in data_dirs),
        "dataset": ", ".join(datasets),
        "split": "train",
        "window": window,
        "offset": offset,
        "frame_rate": frame_rate,
        "train_windows": int((~held_out).sum()),
        "validation_windows": len(validation),
        "validation_files": validation_files,
    }
    return TrainingData(
        skeleton, all_windows.subset(torch.from_numpy(~held_out)), all_windows.subset(validation), description
    )


def _chunks(data: WindowData, size: int = 256):
    for start in range(0, len(data), size):
        yield data.subset(slice(start, start + size))


def _global_motion(skeleton: Skeleton, data: WindowData):
    """Global positions (N, W, J, 3) and root rotation matrices (N, W, 3, 3) of windows."""
    matrices = rotations_torch.quaternion_to_matrix(data.local_quaternions)
    offsets = torch.as_tensor(skeleton.offsets, dtype=torch.float32, device=matrices.device)
    _, positions = forward_kinematics(matrices, data.root_positions, skeleton.parents, offsets)
    return positions, matrices[..., 0, :, :], matrices


def feature_statistics(skeleton: Skeleton, data: WindowData) -> FeatureStatistics:
    def features():
        for chunk in _chunks(data):
            positions, _, matrices = _global_motion(skeleton, chunk)
            yield positions, rotations_torch.matrix_to_rotation_6d(matrices)

    return FeatureStatistics.of(features())


def curves_of(skeleton: Skeleton, data: WindowData) -> torch.Tensor:
    """The phase module's input: motion curves (N, W - 1, J * 3) of every window."""
    curves = []
    for chunk in _chunks(data):
        positions, root_rotations, _ = _global_motion(skeleton, chunk)
        curves.append(motion_curves(positions, root_rotations))
    return torch.cat(curves)


def _curve_windows(curves: torch.Tensor, window: int, count: int, generator) -> torch.Tensor:
    """``count`` random windows (count, J * 3, window) of curves (N, L, J * 3)."""
    clip = torch.randint(curves.shape[0], (count, 1), generator=generator).to(curves.device)
    start = torch.randint(curves.shape[1] - window + 1, (count, 1), generator=generator).to(curves.device)
    return curves[clip, start + torch.arange(window, device=curves.device)].transpose(1, 2)


# ----- the optimisation loop every stage shares -----
def step_generator(seed: int, step: int, rank: int) -> torch.Generator:
    """The random numbers of one step of one process: the same after a resume."""
    generator = torch.Generator()
    generator.manual_seed(int(np.random.SeedSequence([seed, step, rank]).generate_state(1)[0]))
    return generator


def learning_rate(settings: TrainingConfig, step: int, progress: float) -> float:
    warmup = min(1.0, (step + 1) / max(1, settings.warmup_steps))
    return settings.learning_rate * warmup * max(0.0, 1.0 - progress)


def _progress(settings: TrainingConfig, step: int, seconds: float) -> float:
    """How far through its budget (steps or minutes, whichever runs out first) a stage is, 0..1."""
    progress = step / settings.steps
    if settings.minutes is not None:
        progress = max(progress, seconds / (60.0 * settings.minutes))
    return progress


class _StageLoss(nn.Module):
    """The model with its loss as forward(), which DDP needs to synchronise gradients."""

    def __init__(self, model: MotionMAE, phase_model: PeriodicAutoencoder | None):
        super().__init__()
        self.model = model
        self.phase_model = phase_model

    def forward(self, root_positions, local_quaternions, known, scored):
        return self.model.losses(root_positions, local_quaternions, known, self.phase_model, scored)


class _PhaseLoss(nn.Module):
    def __init__(self, phase_model: PeriodicAutoencoder):
        super().__init__()
        self.phase_model = phase_model

    def forward(self, curve_windows):
        return {"reconstruction": self.phase_model.reconstruction_loss(curve_windows)}


@dataclass
class _Run:
    stage: str
    out_dir: Path
    settings: TrainingConfig
    processes: Processes
    start_step: int = 0
    start_seconds: float = 0.0
    optimizer_state: dict | None = None

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / f"{self.stage}.pt"

    def log(self, record: dict) -> None:
        if self.processes.is_main:
            with open(self.out_dir / f"{self.stage}-log.jsonl", "a") as log:
                log.write(json.dumps(record) + "\n")


def _begin(stage: str, out_dir, settings: TrainingConfig, processes: Processes, resume: bool) -> tuple[_Run, dict]:
    """The run, and the checkpoint it resumes from (or None)."""
    out_dir = Path(out_dir)
    run = _Run(stage, out_dir, settings, processes)
    checkpoint = None
    if run.checkpoint_path.exists():
        if not resume:
            raise FileExistsError(f"{run.checkpoint_path} exists; pass --resume to continue it or choose another --out")
        checkpoint = load_checkpoint(run.checkpoint_path)
        training = checkpoint["training"]
        run.start_step, run.start_seconds = int(training["step"]), float(training["seconds"])
        run.optimizer_state = checkpoint["optimizer"]
    if processes.is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(settings.seed)
    return run, checkpoint


def _optimise(run: _Run, loss_module: nn.Module, draw_batch, weights: dict, validate, save) -> dict:
    """Adam with warm-up and linear decay until the budget is spent. ``draw_batch(generator)``
    gives the loss module's inputs, ``validate()`` a dict of numbers, ``save(step, seconds,
    optimizer, windows_per_second)`` writes the checkpoint (both on rank 0 only). Returns the
    final step, time, speed and validation on rank 0, an empty dict elsewhere."""
    settings, processes = run.settings, run.processes
    parameters = [p for p in loss_module.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(parameters, lr=settings.learning_rate)
    if run.optimizer_state is not None:
        optimizer.load_state_dict(run.optimizer_state)
    trained = loss_module
    if processes.world_size > 1:
        trained = nn.parallel.DistributedDataParallel(loss_module)

    step, seconds = run.start_step, run.start_seconds
    windows_per_step = settings.batch_size * processes.world_size
    # the bar counts percent of the budget, since either the steps or the minutes may run out first
    bar = tqdm(total=100, desc=run.stage, bar_format=PROGRESS_FORMAT, disable=not processes.is_main)
    clock = time.perf_counter() - seconds
    sums, summed_steps, validation = {}, 0, None
    step_seconds, steps_timed = 0.0, 0  # time spent in steps alone, for windows per second
    while True:
        seconds = time.perf_counter() - clock
        progress = processes.largest(_progress(settings, step, seconds))
        if progress >= 1.0:
            break
        lr = learning_rate(settings, step, progress)
        for group in optimizer.param_groups:
            group["lr"] = lr
        started = time.perf_counter()
        losses = trained(*draw_batch(step_generator(settings.seed, step, processes.rank)))
        total = sum(weights.get(name, 1.0) * value for name, value in losses.items())
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        step += 1

        step_seconds += time.perf_counter() - started
        steps_timed += 1
        windows_per_second = windows_per_step * steps_timed / step_seconds
        for name, value in losses.items():
            sums[name] = sums.get(name, 0.0) + float(value.detach())
        sums["loss"] = sums.get("loss", 0.0) + float(total.detach())
        summed_steps += 1
        bar.update(round(100 * _progress(settings, step, time.perf_counter() - clock), 1) - bar.n)
        bar.set_postfix_str(f"step {step}, loss {float(total.detach()):.4f}, {windows_per_second:.1f} windows/s")
        if step % LOG_EVERY == 0:
            entry = {"step": step, "seconds": round(time.perf_counter() - clock, 1), "lr": lr}
            entry.update({name: value / summed_steps for name, value in sums.items()})
            entry["windows_per_second"] = round(windows_per_second, 2)
            sums, summed_steps = {}, 0
            run.log(entry)
        if processes.is_main and step % settings.validate_every == 0:
            validation = validate()
            _log_validation(run, step, validation)
        if processes.is_main and step % settings.checkpoint_every == 0:
            save(step, time.perf_counter() - clock, optimizer, windows_per_second)
    bar.close()
    windows_per_second = windows_per_step * steps_timed / step_seconds if steps_timed else None
    if processes.is_main:
        if step % settings.validate_every or validation is None:
            validation = validate()
            _log_validation(run, step, validation)
        save(step, seconds, optimizer, windows_per_second)
        result = {"step": step, "seconds": round(seconds, 1), "windows_per_second": windows_per_second, **validation}
    if processes.world_size > 1:
        torch.distributed.barrier()
    return result if processes.is_main else {}


def _log_validation(run: _Run, step: int, validation: dict) -> None:
    run.log({"step": step, **validation})
    tqdm.write(f"{run.stage} step {step}: " + ", ".join(f"{name} {value:.4f}" for name, value in validation.items()))


def _training_record(run: _Run, data: TrainingData, step: int, seconds: float, windows_per_second, extra=None):
    return {
        "stage": run.stage,
        "step": step,
        "seconds": float(seconds),
        "seed": run.settings.seed,
        "settings": asdict(run.settings),
        "processes": run.processes.world_size,
        "device": run.processes.device.type,
        "windows_per_second": None if windows_per_second is None else float(windows_per_second),
        "data": data.description,
        "torch": str(torch.__version__),
        **(extra or {}),
    }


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
    run, checkpoint = _begin("pae", out_dir, settings, processes, resume)
    config = model_config(size) if checkpoint is None else checkpoint_config(checkpoint, run.checkpoint_path)
    data = load_training_data(data_dir, config.window_length, settings.window_offset, dataset, processes.is_main)
    curves = curves_of(data.skeleton, data.train).to(processes.device)
    validation_curves = curves_of(data.skeleton, data.validation).to(processes.device)

    if checkpoint is None:
        phase_model = PeriodicAutoencoder(data.skeleton.num_joints, config.phase)
        phase_model.set_statistics(*curve_statistics(curves))
    else:
        phase_model = phase_model_from_checkpoint(checkpoint, run.checkpoint_path)
    phase_model.to(processes.device)
    window = config.phase.window
    fixed_windows = _curve_windows(validation_curves, window, 1024, torch.Generator().manual_seed(VALIDATION_SEED))

    def draw_batch(generator):
        return (_curve_windows(curves, window, settings.batch_size, generator),)

    @torch.no_grad()
    def validate():
        return {"validation_reconstruction": float(phase_model.reconstruction_loss(fixed_windows))}

    def save(step, seconds, optimizer, windows_per_second):
        training = _training_record(run, data, step, seconds, windows_per_second, {"size": size})
        save_checkpoint(
            run.checkpoint_path, config, data.skeleton, training, phase_model=phase_model, optimizer=optimizer
        )

    try:
        return _optimise(run, _PhaseLoss(phase_model), draw_batch, {}, validate, save)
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
    run: _Run,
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
        root, quaternions = augmentation.augment_batch(root, quaternions, augment, symmetry, generator)
        return root, quaternions, known, scored

    def validate():
        return validate_model(model, phase_model, validation, masks)

    def save(step, seconds, optimizer, windows_per_second):
        training = _training_record(run, data, step, seconds, windows_per_second, extra)
        save_checkpoint(
            run.checkpoint_path, model.config, data.skeleton, training, model, phase_model, optimizer=optimizer
        )

    weights = {"phase": settings.phase_weight}
    return _optimise(run, _StageLoss(model, phase_model), draw_batch, weights, validate, save)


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
    run, checkpoint = _begin("pretrain", out_dir, settings, processes, resume)
    try:
        if checkpoint is not None:
            model = model_from_checkpoint(checkpoint, run.checkpoint_path)
            phase_model = phase_model_from_checkpoint(checkpoint, run.checkpoint_path) if checkpoint["phase"] else None
            extra = {key: checkpoint["training"].get(key) for key in ("size", "phase_checkpoint")}
            data = load_training_data(data_dir, model.window_length, settings.window_offset, dataset, processes.is_main)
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
        data = load_training_data(data_dir, config.window_length, settings.window_offset, dataset, processes.is_main)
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
    run, checkpoint = _begin("finetune", out_dir, settings, processes, resume)
    try:
        if checkpoint is None:
            source, path, init = load_checkpoint(init_checkpoint), init_checkpoint, str(init_checkpoint)
        else:
            source, path, init = checkpoint, run.checkpoint_path, checkpoint["training"].get("init_checkpoint")
        model = model_from_checkpoint(source, path)
        phase_model = phase_model_from_checkpoint(source, path) if source["phase"] else None
        data = load_training_data(data_dir, model.window_length, settings.window_offset, dataset, processes.is_main)
        _check_same_skeleton(model.skeleton, data, path)
        if model.config.frame_rate is None:  # a model written before the frame rate was recorded
            model.config = replace(model.config, frame_rate=data.description["frame_rate"])
        if checkpoint is not None:
            masks = checkpoint["training"].get("masks", masks)
        extra = {"size": source["training"].get("size"), "init_checkpoint": init, "masks": masks}
        return _train_model(masks, run, data, model, phase_model, extra)
    finally:
        stop_processes()


# ----- commands -----
def _settings_options(command):
    options = [
        click.option(
            "--data",
            "data_dir",
            required=True,
            multiple=True,
            type=click.Path(exists=True),
            help="Folder of BVH files (Bandai-Namco-1/2 or LAFAN1 names) or a clip pack of its train split "
            "(`motionmae pack`), or Human3.6M's h3.6m/dataset with --dataset h36m; its train split is used. "
            "Repeat it to train on several folders of one skeleton.",
        ),
        click.option(
            "--out",
            "out_dir",
            required=True,
            type=click.Path(file_okay=False),
            help="Folder for <stage>.pt and <stage>-log.jsonl.",
        ),
        click.option(
            "--dataset",
            type=click.Choice(TRAINING_DATASETS),
            default=None,
            help="Dataset: BVH naming scheme (detected from the file names when left out) or h36m.",
        ),
        click.option("--steps", type=int, default=None, help="Most optimisation steps."),
        click.option("--minutes", type=float, default=None, help="Most minutes of optimisation."),
        click.option("--batch-size", type=int, default=None, help="Windows per step and process."),
        click.option("--lr", "learning_rate", type=float, default=None, help="Peak learning rate."),
        click.option("--seed", type=int, default=None),
        click.option("--checkpoint-every", type=int, default=None, help="Steps between checkpoints."),
        click.option("--validate-every", type=int, default=None, help="Steps between validations."),
        click.option("--threads", type=int, default=None, help="CPU threads per process (torch.set_num_threads)."),
        click.option("--resume", is_flag=True, help="Continue from <out>/<stage>.pt."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _settings(stage: str, options: dict) -> TrainingConfig:
    if options.get("dataset") == H36M or len(options["data_dir"]) == 1:
        options["data_dir"] = options["data_dir"][0]
    threads = options.pop("threads")
    if threads:
        torch.set_num_threads(threads)
    names = ("steps", "minutes", "batch_size", "learning_rate", "seed", "checkpoint_every", "validate_every")
    changes = {name: options.pop(name) for name in names}
    return replace(STAGE_DEFAULTS[stage], **{name: value for name, value in changes.items() if value is not None})


@click.group("train")
def train_commands():
    """Train MotionMAE: the phase module (pae), then pretrain, then finetune."""


@train_commands.command("pae")
@_settings_options
@click.option("--size", type=click.Choice(sorted(MODEL_SIZES)), default="small", show_default=True)
def pae_command(**options):
    """Train the periodic autoencoder of the phase loss."""
    settings = _settings("pae", options)
    _run_stage(train_phase_module, settings=settings, **options)


@train_commands.command("pretrain")
@_settings_options
@click.option(
    "--phase",
    "phase_checkpoint",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="The pae stage's checkpoint (needed by the +P decoders).",
)
@click.option("--size", type=click.Choice(sorted(MODEL_SIZES)), default="small", show_default=True)
@click.option("--decoder", type=click.Choice(DECODERS), default=None, help="Decoder ablation (default K+P).")
@click.option(
    "--attention",
    type=click.Choice(["divided", "joint"]),
    default=None,
    help="Space-time attention (default divided; paper size: joint).",
)
@click.option("--window", type=int, default=None, help="Frames per window (default 65; H36M-PRED: 35).")
def pretrain_command(**options):
    """Pre-train MotionMAE under unstructured space-time masking."""
    settings = _settings("pretrain", options)
    _run_stage(pretrain, settings=settings, **options)


@train_commands.command("finetune")
@_settings_options
@click.option(
    "--init",
    "init_checkpoint",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="The pretrain stage's checkpoint.",
)
@click.option(
    "--masks",
    type=click.Choice(["mixture", "prediction"]),
    default="mixture",
    show_default=True,
    help="mixture: in-betweening, keys and prediction (the shipped model); prediction: 10 frames known.",
)
def finetune_command(**options):
    """Fine-tune MotionMAE for in-betweening, keyframe infill and prediction."""
    settings = _settings("finetune", options)
    _run_stage(finetune, settings=settings, **options)


def _run_stage(stage_function, **arguments) -> None:
    """Runs a stage for a command: a bad input is an error message, not a traceback."""
    try:
        record = stage_function(**arguments)
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error)) from None
    if record:
        click.echo(json.dumps(record))


def add_training_commands(group: click.Group) -> None:
    """Adds ``train pae | pretrain | finetune`` to a click group (the project's ``motionmae``)."""
    group.add_command(train_commands)


main = train_commands

if __name__ == "__main__":
    main()
