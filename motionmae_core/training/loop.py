"""What every stage shares: its settings, the learning-rate schedule, and the optimisation loop with its
checkpoints, logs, validation and resumption."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed
from torch import nn
from tqdm import tqdm

from ..model.checkpoint import (
    load_checkpoint,
)
from ..model.motionmae import MotionMAE
from ..model.phase import PeriodicAutoencoder
from .data import TrainingData
from .processes import Processes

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
    faster: tuple[float, ...] = ()  # the train clips also played this many times as fast (each)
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


class StageLoss(nn.Module):
    """The model with its loss as forward(), which DDP needs to synchronise gradients."""

    def __init__(self, model: MotionMAE, phase_model: PeriodicAutoencoder | None):
        super().__init__()
        self.model = model
        self.phase_model = phase_model

    def forward(self, root_positions, local_quaternions, known, scored):
        return self.model.losses(root_positions, local_quaternions, known, self.phase_model, scored)


class PhaseLoss(nn.Module):
    def __init__(self, phase_model: PeriodicAutoencoder):
        super().__init__()
        self.phase_model = phase_model

    def forward(self, curve_windows):
        return {"reconstruction": self.phase_model.reconstruction_loss(curve_windows)}


@dataclass
class Run:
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


def begin_run(stage: str, out_dir, settings: TrainingConfig, processes: Processes, resume: bool) -> tuple[Run, dict]:
    """The run, and the checkpoint it resumes from (or None)."""
    out_dir = Path(out_dir)
    run = Run(stage, out_dir, settings, processes)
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


def optimise(run: Run, loss_module: nn.Module, draw_batch, weights: dict, validate, save) -> dict:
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


def _log_validation(run: Run, step: int, validation: dict) -> None:
    run.log({"step": step, **validation})
    tqdm.write(f"{run.stage} step {step}: " + ", ".join(f"{name} {value:.4f}" for name, value in validation.items()))


def training_record(run: Run, data: TrainingData, step: int, seconds: float, windows_per_second, extra=None):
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
