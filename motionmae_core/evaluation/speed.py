"""How fast MotionMAE runs: the SPEED protocol (docs/benchmark.md section 5).

- Inference: 65-frame windows at batch 1 and at the engine's batch
  (``engine.WINDOWS_PER_BATCH``), on the CPU, through the torch model's
  ``complete`` and through the torch-free runtime's (what Blender runs):
  median milliseconds per window after warm-up, the two timed in turns so
  that a busy machine slows both alike; the model's FLOPs per window
  (counted from the configuration), the GFLOP/s that makes, and against it a
  large float32 matrix product's GFLOP/s in numpy and in torch, timed in the
  same run: the machine's practical peak.
- Fill scaling: seconds and peak memory of ``engine.fill_motion`` with the
  shipped model (torch-free runtime) on takes of 1,000 / 10,000 / 100,000
  frames keyed every 10th frame, each in a fresh process (its peak resident
  memory is the fill's, not the benchmark's).
- Training: windows per second of optimisation steps (Adam on
  ``MotionMAE.losses``) on batches of the training shape.
- Blender (optional, needs ``bpy``): seconds to fill every gap of a
  1,000-frame action keyed every 10th frame, end to end (read keys, infer,
  write keys), through the add-on.

FLOPs count the multiply-adds of the matrix products (two FLOPs each):
linear layers, attention scores and their weighted sums, forward
kinematics. Normalisation, activations and softmax are left out, as usual.
"""

from __future__ import annotations

import json
import os
import statistics as stats
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import torch

from .. import runtime
from ..app.blender import blender_function
from ..model import export, masking, rotations_torch
from ..model.config import MODEL_SIZES, ModelConfig, model_config
from ..model.motionmae import FEATURES_PER_TOKEN, MotionMAE
from ..model.phase import PeriodicAutoencoder
from ..motion import bone_names, engine
from ..motion.skeleton import Skeleton
from .provenance import provenance_line

BATCH_SIZE = 16  # the training batch (per process) of training.TrainingConfig


def matmul_flops(config: ModelConfig, num_joints: int, frames: int | None = None) -> dict[str, int]:
    """FLOPs of the matrix products of one window through ``MotionMAE.complete``, by part."""
    frames = frames or config.window_length
    tokens = frames * num_joints
    width, hidden = config.width, config.mlp_ratio * config.width

    def linear(rows: int, inputs: int, outputs: int) -> int:
        return 2 * rows * inputs * outputs

    if config.attention == "divided":
        attentions = 2
        # per head q k^T and weights @ v: 2 * L * L * head size each, over every head: 4 * L^2 * width;
        # over time for every joint, then over joints for every frame
        scores = 4 * width * (num_joints * frames**2 + frames * num_joints**2)
    else:
        attentions = 1
        scores = 4 * width * tokens**2
    if config.uses_kinematics:
        decoder = linear(tokens, width, width) + linear(tokens, width, width) + linear(tokens, width, 3)
        decoder += linear(tokens, width + 3, width) + linear(tokens, width, width) + linear(tokens, width, 6 + 3)
    else:
        decoder = linear(tokens, width, 3) + linear(tokens, width, 6)
    # per joint below the root: its global rotation (3x3 @ 3x3) and its position (3x3 @ 3), every frame
    kinematics = (num_joints - 1) * frames * (2 * 27 + 2 * 9)
    return {
        "embedding": linear(tokens, FEATURES_PER_TOKEN, width),
        "attention projections": config.depth * attentions * 4 * linear(tokens, width, width),
        "attention scores": config.depth * scores,
        "mlp": config.depth * 2 * linear(tokens, width, hidden),
        "prototypes": config.depth * 2 * (linear(num_joints, width, hidden) + linear(frames, width, hidden)),
        "decoder": decoder,
        # the input's features, and for "K" the completed motion's positions as well
        "kinematics": kinematics * (2 if config.uses_kinematics else 1),
    }


def flops_per_window(config: ModelConfig, num_joints: int) -> int:
    return sum(matmul_flops(config, num_joints).values())


def median_milliseconds(function, repeats: int, warmup: int) -> float:
    return interleaved_median_milliseconds([function], repeats, warmup)[0]


def interleaved_median_milliseconds(functions, repeats: int, warmup: int) -> list[float]:
    """Median milliseconds of each function, called in turns: on a shared machine a busy spell then
    slows them all, and their ratios hold."""
    for _ in range(warmup):
        for function in functions:
            function()
    times = [[] for _ in functions]
    for _ in range(repeats):
        for function, samples in zip(functions, times, strict=True):
            start = time.perf_counter()
            function()
            samples.append(time.perf_counter() - start)
    return [1e3 * stats.median(samples) for samples in times]


@dataclass(frozen=True)
class InferenceSpeed:
    torch_ms: float  # per window
    runtime_ms: float
    flops: int  # per window
    batch: int = 1

    def gflops_per_second(self, milliseconds: float) -> float:
        return self.flops / (milliseconds * 1e6)


def inference_speed(model: MotionMAE, repeats: int = 50, warmup: int = 5, batch: int = 1) -> InferenceSpeed:
    """Milliseconds per window (of ``batch`` windows a call) of the torch model and of its runtime export,
    on the CPU, timed in turns."""
    model = model.cpu().eval()
    runtime_model = runtime.model_from_arrays(export.runtime_arrays(model))
    window = tuple(np.repeat(part, batch, axis=0) for part in export.check_window(model))
    torch_ms, runtime_ms = interleaved_median_milliseconds(
        [lambda: model.complete(*window), lambda: runtime_model.complete(*window)], repeats, warmup
    )
    return InferenceSpeed(
        torch_ms=torch_ms / batch,
        runtime_ms=runtime_ms / batch,
        flops=flops_per_window(model.config, model.skeleton.num_joints),
        batch=batch,
    )


def peak_matmul_gflops(size: int = 1024, repeats: int = 10) -> tuple[float, float]:
    """GFLOP/s of a (size x size) @ (size x size) float32 matrix product in numpy and in torch, timed in
    turns: about the most the machine's CPU does at the moment."""
    rng = np.random.default_rng(0)
    a, b = (rng.standard_normal((size, size)).astype(np.float32) for _ in range(2))
    ta, tb = torch.from_numpy(a), torch.from_numpy(b)
    numpy_ms, torch_ms = interleaved_median_milliseconds([lambda: a @ b, lambda: ta @ tb], repeats, warmup=2)
    flops = 2 * size**3
    return flops / (numpy_ms * 1e6), flops / (torch_ms * 1e6)


def synthetic_windows(batch: int, frames: int, num_joints: int, generator: torch.Generator):
    """Windows of the training shape: a drifting root and joints swinging at their own rates."""
    time_axis = torch.arange(frames, dtype=torch.float32)[None, :, None, None]
    rate = 0.05 + 0.1 * torch.rand(batch, 1, num_joints, 3, generator=generator)
    phase = 6.28 * torch.rand(batch, 1, num_joints, 3, generator=generator)
    quaternions = rotations_torch.axis_angle_to_quaternion(0.4 * torch.sin(rate * time_axis + phase))
    velocity = torch.randn(batch, 1, 3, generator=generator) * torch.tensor([2.0, 0.0, 2.0])
    root = torch.tensor([0.0, 90.0, 0.0]) + velocity * time_axis[..., 0]
    return root, quaternions


def training_speed(
    config: ModelConfig, skeleton: Skeleton, batch_size: int = BATCH_SIZE, steps: int = 10, warmup: int = 2
) -> float:
    """Windows per second of Adam steps on ``MotionMAE.losses`` (fine-tuning masks, the phase loss
    where the decoder has one), on the CPU."""
    torch.manual_seed(0)
    model = MotionMAE(config, skeleton).train()
    phase_model = PeriodicAutoencoder(skeleton.num_joints, config.phase).requires_grad_(False)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    generator = torch.Generator().manual_seed(0)
    frames, joints = config.window_length, skeleton.num_joints
    batches = [
        (*synthetic_windows(batch_size, frames, joints, generator), *masking.finetune_mask(batch_size, frames, joints))
        for _ in range(min(4, warmup + steps))
    ]

    def step(index: int) -> None:
        root, quaternions, known, scored = batches[index % len(batches)]
        losses = model.losses(root, quaternions, known, phase_model if config.uses_phase else None, scored)
        optimizer.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        optimizer.step()

    for index in range(warmup):
        step(index)
    start = time.perf_counter()
    for index in range(steps):
        step(index)
    return batch_size * steps / (time.perf_counter() - start)


def benchmark_skeleton() -> Skeleton:
    """Bandai-Namco-2's joints and hierarchy with made-up bone lengths: what shapes the cost."""
    offsets = np.random.default_rng(0).normal(size=(len(bone_names.BANDAI_NAMCO_2_PARENTS), 3)) * 10.0
    return Skeleton(bone_names.BANDAI_NAMCO_2_JOINTS, np.array(bone_names.BANDAI_NAMCO_2_PARENTS), offsets)


# One fill in a fresh process that never imports torch (as in Blender): argv frames, key_every, model path;
# prints the fill's seconds, the windows the model ran, and the process's peak resident memory, as JSON.
FILL_IN_A_FRESH_PROCESS = """
import json, resource, sys, time
from pathlib import Path
import numpy as np
from motionmae_core.motion import engine, rotations
from motionmae_core import runtime
from motionmae_core.motion.skeleton import Motion

frames, key_every = int(sys.argv[1]), int(sys.argv[2])
model = runtime.load_model(sys.argv[3])
skeleton = model.skeleton
rates = np.random.default_rng(0).uniform(0.03, 0.1, (1, skeleton.num_joints, 3))
mean_pose = rotations.rotation_6d_to_quaternion(model.rotation_mean.astype(np.float64))
swing = rotations.axis_angle_to_quaternion(0.3 * np.sin(np.arange(frames)[:, None, None] * rates))
root = model.position_mean[0].astype(np.float64) + np.arange(frames)[:, None] * [1.0, 0.0, 0.0]
motion = Motion(skeleton, root, rotations.quaternion_multiply(mean_pose, swing), model.frame_time or 1 / 30, "speed")
known = np.zeros((frames, skeleton.num_joints), dtype=bool)
known[::key_every] = known[-1] = True
windows = []
complete = model.complete
model.complete = lambda root, quaternions, known: windows.append(len(root)) or complete(root, quaternions, known)

def peak_kb():  # this process's own peak (ru_maxrss keeps the parent's across exec on Linux)
    status = Path("/proc/self/status")
    if status.exists():
        return next(int(line.split()[1]) for line in status.read_text().splitlines() if line.startswith("VmHWM:"))
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // (1024 if sys.platform == "darwin" else 1)


before = peak_kb()
start = time.perf_counter()
engine.fill_motion(motion, known, model)
seconds = time.perf_counter() - start
peak = peak_kb()
print(json.dumps({"seconds": seconds, "windows": sum(windows), "rss_before_kb": before, "peak_rss_kb": peak}))
"""
FILL_SIZES = (1_000, 10_000, 100_000)


@dataclass(frozen=True)
class FillScaling:
    frames: int
    seconds: float
    windows: int  # through the model, the held-out refill's included
    rss_before_mb: float  # the process with numpy and the model loaded
    peak_rss_mb: float


def fill_scaling(model_path: Path, frames: int, key_every: int = 10) -> FillScaling:
    """``engine.fill_motion`` with the runtime model of ``model_path`` on a synthetic ``frames``-frame take (the
    model's mean pose swinging, the root walking) keyed every ``key_every`` frames and on its last, timed in a
    fresh process."""
    package_root = str(Path(__file__).resolve().parents[2])
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(
        [sys.executable, "-c", FILL_IN_A_FRESH_PROCESS, str(frames), str(key_every), str(model_path)],
        capture_output=True, text=True, env=environment, check=False,
    )  # fmt: skip
    if result.returncode != 0:
        raise RuntimeError(f"the {frames}-frame fill failed: {result.stderr.strip()[-2000:]}")
    values = json.loads(result.stdout.strip().splitlines()[-1])
    return FillScaling(
        frames, values["seconds"], values["windows"], values["rss_before_kb"] / 1024, values["peak_rss_kb"] / 1024
    )


def scaling_lines(model_path: Path, sizes) -> list[str]:
    rows = [fill_scaling(model_path, frames) for frames in sizes]
    lines = [
        f"engine.fill_motion, {model_path.name} (torch-free runtime), synthetic take, keys every 10th frame, "
        "one fresh process per take:",
        f"{'frames':>9}{'windows':>9}{'seconds':>10}{'ms/window':>11}{'x first':>9}{'RSS before MB':>15}"
        f"{'peak RSS MB':>13}",
    ]
    for row in rows:
        lines.append(
            f"{row.frames:>9,}{row.windows:>9,}{row.seconds:>10.2f}{1e3 * row.seconds / max(row.windows, 1):>11.2f}"
            f"{row.seconds / rows[0].seconds:>9.1f}{row.rss_before_mb:>15.0f}{row.peak_rss_mb:>13.0f}"
        )
    return lines


def speed_table(
    label: str,
    model: MotionMAE,
    repeats: int,
    training_steps: int,
    threads: int,
    blender: bool,
    fill_sizes=(),
    fill_model: Path | None = None,
) -> str:
    config = model.config
    batch = engine.WINDOWS_PER_BATCH
    numpy_peak, torch_peak = peak_matmul_gflops()
    inference = {1: inference_speed(model, repeats)}
    inference[batch] = inference_speed(model, max(3, repeats // 10), warmup=1, batch=batch)
    training = training_speed(config, model.skeleton, steps=training_steps)
    blas_threads = os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS") or "its default"
    lines = [
        f"SPEED: {label}: {config.attention} attention, decoder {config.decoder}, width {config.width}, "
        f"depth {config.depth}, heads {config.heads}, mlp x{config.mlp_ratio}; "
        f"{model.skeleton.num_joints} joints, {config.window_length}-frame windows",
        provenance_line(),
        f"torch threads {threads}; numpy BLAS threads: {blas_threads} (OPENBLAS_NUM_THREADS / OMP_NUM_THREADS) "
        f"for the peak product, one a pass of windows in the runtime (a pass per core); medians, torch and "
        f"runtime timed in turns",
        "",
        f"{'measure':<48}{'value':>12}",
        f"{'FLOPs per window (matrix products)':<48}{inference[1].flops / 1e6:>10.1f} M",
        f"{'float32 1024x1024 matrix product, numpy, GFLOP/s':<48}{numpy_peak:>12.2f}",
        f"{'float32 1024x1024 matrix product, torch, GFLOP/s':<48}{torch_peak:>12.2f}",
    ]
    for size, speed in inference.items():
        lines += [
            f"{f'torch model, ms per window (batch {size})':<48}{speed.torch_ms:>12.2f}",
            f"{f'runtime (numpy), ms per window (batch {size})':<48}{speed.runtime_ms:>12.2f}",
            f"{f'runtime / torch (batch {size})':<48}{speed.runtime_ms / speed.torch_ms:>12.2f}",
            f"{f'torch model, GFLOP/s (batch {size})':<48}{speed.gflops_per_second(speed.torch_ms):>12.2f}",
            f"{f'runtime (numpy), GFLOP/s (batch {size})':<48}{speed.gflops_per_second(speed.runtime_ms):>12.2f}",
        ]
    lines.append(f"{f'training, windows/s (batch {BATCH_SIZE})':<48}{training:>12.1f}")
    if blender:
        time_fill = blender_function("time_fill")
        for name, interpolate in (("runtime model", False), ("Interpolation", True)):
            report = time_fill(model, interpolate=interpolate)
            lines.append(f"{f'Blender, 1,000-frame fill, s ({name})':<48}{report.seconds:>12.2f}")
            lines.append(f"  ({report.message()}, keys every 10th frame)")
    if fill_sizes:
        if fill_model is None:
            raise click.ClickException("the fill scaling needs the shipped model (motionmae_core/weights/*.npz)")
        lines += ["", *scaling_lines(fill_model, fill_sizes)]
    return "\n".join(lines)


def fill_sizes_option(text: str, skip_100k: bool = False) -> list[int]:
    """--fill-sizes ("1000,10000") as frame counts, those of 100,000 frames or more left out with --skip-100k."""
    try:
        sizes = [int(size) for size in text.replace(" ", "").split(",") if size]
    except ValueError as error:
        raise click.BadParameter(f"not a list of frame counts: {text!r}", param_hint="--fill-sizes") from error
    return [size for size in sizes if not (skip_100k and size >= 100_000)]


def add_speed_command(group: click.Group) -> None:
    @group.command("bench-speed")
    @click.option(
        "--checkpoint",
        type=click.Path(exists=True, dir_okay=False, path_type=Path),
        help="A trained model; default: random weights of --size on the Bandai-Namco-2 skeleton.",
    )
    @click.option("--size", type=click.Choice(sorted(MODEL_SIZES)), default="small", show_default=True)
    @click.option("--repeats", default=50, show_default=True, help="Timed inference runs (after 5 warm-up runs).")
    @click.option("--training-steps", default=10, show_default=True, help="Timed optimisation steps.")
    @click.option("--threads", default=2, show_default=True, help="torch's CPU threads.")
    @click.option("--blender", is_flag=True, help="Also time the add-on on a 1,000-frame action (needs bpy).")
    @click.option(
        "--fill-sizes",
        default=",".join(str(size) for size in FILL_SIZES),
        show_default=True,
        help="Take lengths (frames) of the fill scaling table; empty: none.",
    )
    @click.option("--skip-100k", is_flag=True, help="Leave the 100,000-frame take out of the fill scaling table.")
    def bench_speed(
        checkpoint: Path | None,
        size: str,
        repeats: int,
        training_steps: int,
        threads: int,
        blender: bool,
        fill_sizes: str,
        skip_100k: bool,
    ):
        """Time inference (torch and the torch-free runtime), training, fills of growing takes and (with
        --blender) the add-on: docs/benchmark.md section 5."""
        torch.set_num_threads(threads)
        sizes = fill_sizes_option(fill_sizes, skip_100k)
        if checkpoint is not None:
            from ..model.checkpoint import load_model

            try:
                model, label = load_model(checkpoint), str(checkpoint)
            except (OSError, ValueError) as error:
                raise click.ClickException(str(error)) from error
        else:
            torch.manual_seed(0)
            model, label = MotionMAE(model_config(size), benchmark_skeleton()).eval(), f"{size} (random weights)"
        try:
            table = speed_table(
                label, model, repeats, training_steps, threads, blender, sizes, runtime.shipped_model_path()
            )
        except ImportError as error:
            raise click.ClickException(f"--blender needs bpy and the add-on: {error}") from error
        click.echo(table)
