"""The SPEED protocol: FLOPs counted from the configuration, timings, the bench-speed command."""

from __future__ import annotations

import click
import pytest
import torch
from click.testing import CliRunner
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from motionmae_core import runtime
from motionmae_core.evaluation import speed
from motionmae_core.model import MotionMAE, export, model_config
from motionmae_core.model.config import ATTENTION_KINDS


@pytest.fixture(autouse=True)
def one_thread():
    """torch on one thread, as before afterwards: on a shared CPU two threads can wait on each other for long."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("attention", ATTENTION_KINDS)
@pytest.mark.parametrize("decoder", ("B", "K+P"))
@pytest.mark.parametrize("size", ("tiny", "small"))
def test_flops_from_the_config_equal_torchs_count(size, decoder, attention):
    model = MotionMAE(model_config(size, decoder=decoder, attention=attention), speed.benchmark_skeleton()).eval()
    # the math backend of attention is made of matrix products that the counter sees
    with FlopCounterMode(display=False) as counter, sdpa_kernel([SDPBackend.MATH]):
        model.complete(*export.check_window(model))
    assert speed.flops_per_window(model.config, model.skeleton.num_joints) == counter.get_total_flops()


def test_inference_and_training_speeds_are_measured():
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), speed.benchmark_skeleton()).eval()
    inference = speed.inference_speed(model, repeats=3, warmup=1)
    assert inference.torch_ms > 0 and inference.runtime_ms > 0
    assert inference.flops == speed.flops_per_window(model.config, 21)
    assert inference.gflops_per_second(inference.runtime_ms) == pytest.approx(
        inference.flops / inference.runtime_ms / 1e6
    )
    assert speed.training_speed(model.config, model.skeleton, batch_size=4, steps=2, warmup=1) > 0
    batched = speed.inference_speed(model, repeats=2, warmup=1, batch=3)
    assert batched.batch == 3 and batched.torch_ms > 0 and batched.runtime_ms > 0
    numpy_peak, torch_peak = speed.peak_matmul_gflops(size=128, repeats=2)
    assert numpy_peak > 0 and torch_peak > 0


def test_fill_scaling_fills_in_a_fresh_process_and_measures_its_memory():
    row = speed.fill_scaling(runtime.shipped_model_path(), frames=80)
    # windows every half window, then the held-out refill's
    assert row.frames == 80 and row.windows >= 2 and row.seconds > 0
    assert 0 < row.rss_before_mb <= row.peak_rss_mb < 1024  # this process's own, not the parent's (torch)


def test_bench_speed_command_prints_config_commit_and_hardware():
    group = click.Group()
    speed.add_speed_command(group)
    arguments = ["bench-speed", "--size", "tiny", "--repeats", "2", "--training-steps", "1", "--threads", "1"]
    arguments += ["--fill-sizes", "70,140"]
    result = CliRunner().invoke(group, arguments)
    assert result.exit_code == 0, result.output
    for expected in (
        "tiny (random weights)",
        "divided attention, decoder K+P",
        "commit ",
        "hardware: ",
        "torch threads 1",
        "FLOPs per window",
        "runtime (numpy), ms per window (batch 1)",
        "runtime (numpy), ms per window (batch 32)",
        "runtime / torch (batch 32)",
        "1024x1024 matrix product, numpy, GFLOP/s",
        "training, windows/s",
        "peak RSS MB",
    ):
        assert expected in result.output
    assert [line.split()[0] for line in result.output.splitlines()[-2:]] == ["70", "140"]


def test_fill_sizes_option():
    assert speed.fill_sizes_option("1000, 10000,100000") == [1000, 10000, 100000]
    assert speed.fill_sizes_option("1000,10000,100000", skip_100k=True) == [1000, 10000]
    assert speed.fill_sizes_option("") == []
    with pytest.raises(click.BadParameter, match="frame counts"):
        speed.fill_sizes_option("1k")


@pytest.mark.blender
def test_blender_fill_is_timed_end_to_end(bpy_module):
    torch.manual_seed(0)
    model = MotionMAE(model_config("tiny"), speed.benchmark_skeleton()).eval()
    from blender_addon import blender_jobs

    report = blender_jobs.time_fill(model, frames=200)
    # keys on 1, 11, ..., 191, 200; an untrained model changes the take as much as the take with every other key
    # left out, which the engine takes for invented motion: it keeps the curves and keys nothing
    assert report.gaps == 20 and report.kept_curves and report.frames == report.bones == 0
    assert report.seconds > 0
    interpolated = blender_jobs.time_fill(model, frames=200, interpolate=True)
    assert interpolated.gaps == 20 and interpolated.frames == 200 - 21 and interpolated.bones == 21
