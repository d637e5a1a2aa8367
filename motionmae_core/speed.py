"""How fast MotionMAE runs: the SPEED protocol (BENCHMARK.md section 4).

- Inference: one 65-frame window, batch 1, on the CPU, through the torch
  model's ``complete`` and through the torch-free runtime's (what Blender
  runs): median milliseconds after warm-up, the model's FLOPs per window
  (counted from the configuration) and the GFLOP/s that makes.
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

import os
import statistics as stats
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import torch

from . import bone_names, export, rotations, rotations_torch, runtime
from .model import masking
from .model.config import MODEL_SIZES, ModelConfig, model_config
from .model.motionmae import FEATURES_PER_TOKEN, MotionMAE
from .model.phase import PeriodicAutoencoder
from .provenance import provenance_line
from .skeleton import Motion, Skeleton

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
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1e3 * stats.median(times)


@dataclass(frozen=True)
class InferenceSpeed:
    torch_ms: float
    runtime_ms: float
    flops: int  # per window

    def gflops_per_second(self, milliseconds: float) -> float:
        return self.flops / (milliseconds * 1e6)


def inference_speed(model: MotionMAE, repeats: int = 50, warmup: int = 5) -> InferenceSpeed:
    """Milliseconds per window (batch 1) of the torch model and of its runtime export, on the CPU."""
    model = model.cpu().eval()
    runtime_model = runtime.model_from_arrays(export.runtime_arrays(model))
    window = export.check_window(model)
    return InferenceSpeed(
        torch_ms=median_milliseconds(lambda: model.complete(*window), repeats, warmup),
        runtime_ms=median_milliseconds(lambda: runtime_model.complete(*window), repeats, warmup),
        flops=flops_per_window(model.config, model.skeleton.num_joints),
    )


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


def blender_fill(model: MotionMAE, frames: int = 1000, key_every: int = 10):
    """The add-on's report (with its seconds, end to end: read keys, infer with the runtime,
    write keys) of filling every gap of a ``frames``-frame action keyed every ``key_every``
    frames and on its last, in ``bpy``."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="motionmae-blender-"))
    import bpy

    import blender_addon
    from blender_addon import fill, keys

    from .bvh import write_bvh

    rng = np.random.default_rng(0)
    skeleton = model.skeleton
    mean_pose = rotations.rotation_6d_to_quaternion(model.rotation_mean.cpu().numpy().astype(np.float64))
    swing = 0.3 * np.sin(np.arange(frames)[:, None, None] * rng.uniform(0.03, 0.1, (1, skeleton.num_joints, 3)))
    local_quaternions = rotations.quaternion_multiply(mean_pose, rotations.axis_angle_to_quaternion(swing))
    root_positions = model.position_mean[0].cpu().numpy() + np.arange(frames)[:, None] * [1.0, 0.0, 0.0]
    motion = Motion(skeleton, root_positions, local_quaternions, 1 / 30, "speed")
    runtime_model = runtime.model_from_arrays(export.runtime_arrays(model))

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_enable(module="io_anim_bvh")
    blender_addon.register()
    try:
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "speed.bvh"
            write_bvh(path, motion)
            bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode="QUATERNION", update_scene_fps=True)
        armature = bpy.context.object
        keyed_frames = np.unique(np.append(np.arange(1, frames + 1, key_every), frames))
        keys.keep_keys(keys.action_fcurves(armature), keyed_frames, keys.KeyStyle())
        return fill.fill_gaps(armature, bpy.context.scene, method=runtime_model)
    finally:
        blender_addon.unregister()


def speed_table(label: str, model: MotionMAE, repeats: int, training_steps: int, threads: int, blender: bool) -> str:
    inference = inference_speed(model, repeats)
    training = training_speed(model.config, model.skeleton, steps=training_steps)
    config = model.config
    lines = [
        f"SPEED: {label}: {config.attention} attention, decoder {config.decoder}, width {config.width}, "
        f"depth {config.depth}, heads {config.heads}, mlp x{config.mlp_ratio}; "
        f"{model.skeleton.num_joints} joints, {config.window_length}-frame windows",
        provenance_line(),
        f"torch threads {threads}; numpy uses its BLAS's own thread count (OPENBLAS_NUM_THREADS)",
        "",
        f"{'measure':<44}{'value':>12}",
        f"{'FLOPs per window (matrix products)':<44}{inference.flops / 1e6:>10.1f} M",
        f"{'torch model, ms per window (batch 1)':<44}{inference.torch_ms:>12.2f}",
        f"{'runtime (numpy), ms per window (batch 1)':<44}{inference.runtime_ms:>12.2f}",
        f"{'torch model, GFLOP/s':<44}{inference.gflops_per_second(inference.torch_ms):>12.2f}",
        f"{'runtime (numpy), GFLOP/s':<44}{inference.gflops_per_second(inference.runtime_ms):>12.2f}",
        f"{f'training, windows/s (batch {BATCH_SIZE})':<44}{training:>12.1f}",
    ]
    if blender:
        report = blender_fill(model)
        lines.append(f"{'Blender, fill a 1,000-frame action, s':<44}{report.seconds:>12.2f}")
        lines.append(f"  ({report.message()}, keys every 10th frame, runtime model)")
    return "\n".join(lines)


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
    def bench_speed(checkpoint: Path | None, size: str, repeats: int, training_steps: int, threads: int, blender):
        """Time inference (torch and the torch-free runtime), training and (with --blender) the add-on: BENCHMARK.md
        section 4."""
        torch.set_num_threads(threads)
        if checkpoint is not None:
            from .checkpoint import load_model

            try:
                model, label = load_model(checkpoint), str(checkpoint)
            except (OSError, ValueError) as error:
                raise click.ClickException(str(error)) from error
        else:
            torch.manual_seed(0)
            model, label = MotionMAE(model_config(size), benchmark_skeleton()).eval(), f"{size} (random weights)"
        try:
            click.echo(speed_table(label, model, repeats, training_steps, threads, blender))
        except ImportError as error:
            raise click.ClickException(f"--blender needs bpy and the add-on: {error}") from error
