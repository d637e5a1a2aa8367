"""Training: the schedule, the three stages on a few real clips, checkpoints, resuming, the commands."""

from __future__ import annotations

import json

import click
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from motionmae_core.data import h36m_windows
from motionmae_core.evaluation import benchmark, prediction
from motionmae_core.model import masking
from motionmae_core.model.checkpoint import load_checkpoint, load_model
from motionmae_core.training import commands, loop, stages
from motionmae_core.training.data import load_training_data
from motionmae_core.training.loop import TrainingConfig, learning_rate, step_generator

# 25 clips: 20 in the train split (one of them held out for validation), 5 in the test split
CLIPS = [f"dataset-2_walk_active_{number:03d}.bvh" for number in range(1, 26)]


@pytest.fixture(scope="module")
def clips_dir(bandai_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("clips")
    for name in CLIPS:
        (folder / name).symlink_to(bandai_dir / name)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MOTIONMAE_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield folder


def test_learning_rate_warms_up_then_decays_linearly_to_zero():
    settings = TrainingConfig(steps=1000, learning_rate=1e-3, warmup_steps=100)
    assert learning_rate(settings, 0, 0.0) == pytest.approx(1e-5)
    assert learning_rate(settings, 99, 0.099) == pytest.approx(1e-3 * 0.901)
    assert learning_rate(settings, 500, 0.5) == pytest.approx(5e-4)
    assert learning_rate(settings, 1000, 1.0) == 0.0


def test_progress_is_steps_or_minutes_whichever_runs_out_first():
    settings = TrainingConfig(steps=1000, minutes=2.0)
    assert loop._progress(settings, 100, 6.0) == pytest.approx(0.1)
    assert loop._progress(settings, 100, 60.0) == pytest.approx(0.5)
    assert loop._progress(TrainingConfig(steps=1000), 100, 1e6) == pytest.approx(0.1)


def test_step_generators_repeat_per_step_and_differ_per_rank():
    draw = [torch.rand(4, generator=step_generator(0, step, rank)) for step, rank in ((5, 0), (5, 0), (5, 1), (6, 0))]
    assert torch.equal(draw[0], draw[1])
    assert not torch.equal(draw[0], draw[2]) and not torch.equal(draw[0], draw[3])


@pytest.mark.real_data
def test_validation_windows_come_from_held_out_files(clips_dir):
    data = load_training_data(clips_dir, 65, 10, progress=False)
    assert data.skeleton.num_joints == 21
    assert data.description["train_windows"] == len(data.train) > 5 * len(data.validation) > 0
    assert data.train.local_quaternions.dtype == torch.float32
    assert data.train.local_quaternions.shape[1:] == (65, 21, 4)
    # no validation window is a training window
    train = data.train.root_positions.flatten(1)
    for window in data.validation.root_positions.flatten(1):
        assert not torch.isclose(train, window).all(1).any()


@pytest.mark.real_data
def test_faster_copies_add_train_windows_and_keep_validation_at_the_files_pace(clips_dir):
    data = load_training_data(clips_dir, 65, 10, progress=False)
    faster = load_training_data(clips_dir, 65, 10, progress=False, faster=(2.0,))
    assert faster.description["faster"] == [2.0]
    torch.testing.assert_close(faster.validation.root_positions, data.validation.root_positions)
    # the clips' own windows first, then those of their train files at twice the pace: fewer than half as many
    # (a clip half as long gives fewer than half the windows)
    assert torch.equal(faster.train.root_positions[: len(data.train)], data.train.root_positions)
    added = len(faster.train) - len(data.train)
    assert 0.1 * len(data.train) < added < 0.5 * len(data.train)

    # twice the pace: the root travels about twice as far per frame
    def step(windows):
        return (windows.root_positions[:, 1:, [0, 2]] - windows.root_positions[:, :-1, [0, 2]]).norm(dim=-1).mean()

    ratio = step(faster.train.subset(slice(len(data.train), None))) / step(data.train)
    assert 1.8 < float(ratio) < 2.2


@pytest.mark.real_data
@pytest.mark.slow
def test_three_stages_write_checkpoints_logs_and_resume(clips_dir, tmp_path):
    out = tmp_path / "run"
    fast = {"checkpoint_every": 4, "validate_every": 3, "warmup_steps": 2}
    record = stages.train_phase_module(
        clips_dir, out, size="tiny", settings=TrainingConfig(steps=30, batch_size=32, window_offset=20, **fast)
    )
    assert record["step"] == 30 and record["validation_reconstruction"] > 0
    pae = load_checkpoint(out / "pae.pt")
    assert pae["model"] is None and pae["phase"] is not None and pae["training"]["stage"] == "pae"

    record = stages.pretrain(
        clips_dir, out, out / "pae.pt", size="tiny", settings=TrainingConfig(steps=6, batch_size=4, **fast)
    )
    assert record["step"] == 6
    assert {"validation_phase", "l2p_15", "l2p_30_vs_first_guess", "l2p_prediction_vs_first_guess"} <= set(record)
    pretrained = load_checkpoint(out / "pretrain.pt")
    assert pretrained["training"]["step"] == 6 and pretrained["training"]["data"]["dataset"] == "bandai"
    assert pretrained["config"]["decoder"] == "K+P" and pretrained["phase"] is not None

    settings = TrainingConfig(steps=4, batch_size=4, **fast)
    stages.finetune(clips_dir, out, out / "pretrain.pt", settings=settings)
    finetuned = load_checkpoint(out / "finetune.pt")
    assert finetuned["training"]["stage"] == "finetune" and finetuned["training"]["step"] == 4
    assert finetuned["training"]["init_checkpoint"] == str(out / "pretrain.pt")
    # fine-tuning starts from the pre-trained weights, and moves them
    assert not torch.equal(finetuned["model"]["norm.weight"], pretrained["model"]["norm.weight"])

    log = [json.loads(line) for line in (out / "pretrain-log.jsonl").read_text().splitlines()]
    assert [entry["step"] for entry in log if "l2p_15" in entry] == [3, 6]

    with pytest.raises(FileExistsError, match="pass --resume"):
        stages.finetune(clips_dir, out, out / "pretrain.pt", settings=settings)
    longer = TrainingConfig(steps=6, batch_size=4)
    record = stages.finetune(clips_dir, out, out / "pretrain.pt", settings=longer, resume=True)
    assert record["step"] == 6 and load_checkpoint(out / "finetune.pt")["training"]["step"] == 6

    model = load_model(out / "finetune.pt")
    data = load_training_data(clips_dir, 65, 10, progress=False)
    root, quaternions = data.validation.root_positions[:2], data.validation.local_quaternions[:2]
    known = masking.inbetweening_mask(2, 65, 21, (15, 15))
    filled_root, filled = model.complete(root, quaternions, known)
    assert torch.equal(filled[known], quaternions[known]) and torch.equal(filled_root[:, :10], root[:, :10])
    assert torch.isfinite(filled).all() and torch.isfinite(filled_root).all()


@pytest.mark.real_data
@pytest.mark.slow
def test_commands_train_a_baseline_decoder_and_refuse_to_overwrite(clips_dir, tmp_path):
    runner = CliRunner()
    common = ["pretrain", "--data", str(clips_dir), "--size", "tiny", "--steps", "3", "--batch-size", "2"]
    arguments = [*common, "--out", str(tmp_path / "baseline"), "--decoder", "B", "--threads", "2", "--faster", "2"]
    result = runner.invoke(commands.main, arguments)
    assert result.exit_code == 0, result.output
    assert json.loads(result.output.strip().splitlines()[-1])["step"] == 3
    checkpoint = load_checkpoint(tmp_path / "baseline" / "pretrain.pt")
    assert checkpoint["config"]["decoder"] == "B" and checkpoint["phase"] is None
    assert checkpoint["training"]["settings"]["faster"] == (2.0,)
    assert checkpoint["training"]["data"]["faster"] == [2.0]
    slower = runner.invoke(commands.main, [*common, "--out", str(tmp_path / "slower"), "--faster", "0.5"])
    assert slower.exit_code != 0 and "--faster" in slower.output

    again = runner.invoke(commands.main, arguments)
    assert again.exit_code != 0 and "pass --resume" in again.output

    needs_phase = runner.invoke(commands.main, [*common, "--out", str(tmp_path / "phase")])
    assert needs_phase.exit_code != 0 and "needs the phase module" in needs_phase.output


def test_add_training_commands_adds_the_train_group():
    @click.group()
    def cli():
        pass

    commands.add_training_commands(cli)
    result = CliRunner().invoke(cli, ["train", "--help"])
    assert result.exit_code == 0
    assert all(stage in result.output for stage in ("pae", "pretrain", "finetune"))


@pytest.mark.real_data
@pytest.mark.slow
def test_a_resumed_run_ends_where_the_uninterrupted_run_does(clips_dir, tmp_path, monkeypatch):
    settings = TrainingConfig(steps=2, batch_size=2, validate_every=100)
    stages.pretrain(clips_dir, tmp_path / "pre", size="tiny", decoder="K", settings=settings)
    init = tmp_path / "pre" / "pretrain.pt"

    saved_steps = {}
    save = stages.save_checkpoint

    def save_and_keep(path, *arguments, **keywords):
        written = save(path, *arguments, **keywords)
        saved_steps[arguments[2]["step"]] = written.read_bytes()
        return written

    monkeypatch.setattr(stages, "save_checkpoint", save_and_keep)
    settings = TrainingConfig(steps=6, batch_size=2, checkpoint_every=3, validate_every=100)
    stages.finetune(clips_dir, tmp_path / "whole", init, settings=settings)
    assert sorted(saved_steps) == [3, 6]

    (tmp_path / "resumed").mkdir()
    (tmp_path / "resumed" / "finetune.pt").write_bytes(saved_steps[3])
    stages.finetune(clips_dir, tmp_path / "resumed", init, settings=settings, resume=True)
    whole = load_checkpoint(tmp_path / "whole" / "finetune.pt")
    resumed = load_checkpoint(tmp_path / "resumed" / "finetune.pt")
    assert resumed["training"]["step"] == 6
    assert all(torch.equal(whole["model"][name], resumed["model"][name]) for name in whole["model"])


@pytest.mark.real_data
@pytest.mark.slow
def test_human36m_pretrain_then_prediction_finetune(h36m_dir, tmp_path):
    """The same stages on Human3.6M (train S1/S6/S7/S8/S9, validation S11), 35-frame windows, decoder
    K (no phase module needed), fine-tuned on the prediction masks alone; the model runs through
    the engine on H36M-PRED test windows."""
    out = tmp_path / "h36m"
    fast = {"checkpoint_every": 100, "validate_every": 100, "warmup_steps": 1, "window_offset": 10}
    settings = TrainingConfig(steps=2, batch_size=4, **fast)
    stages.pretrain(h36m_dir, out, size="tiny", decoder="K", window=35, settings=settings, dataset="h36m")
    record = stages.finetune(h36m_dir, out, out / "pretrain.pt", masks="prediction", settings=settings, dataset="h36m")
    assert "l2p_15" in record and "l2p_30" not in record  # a 30-frame transition does not fit 35 frames
    assert record["l2p_prediction_vs_first_guess"] > 0
    finetuned = load_checkpoint(out / "finetune.pt")
    assert finetuned["config"]["window_length"] == 35 and finetuned["training"]["masks"] == "prediction"
    data = finetuned["training"]["data"]
    assert data["dataset"] == "h36m" and data["validation_files"] == "subject S11" and data["train_windows"] > 5000

    model = load_model(out / "finetune.pt")
    test_set = h36m_windows.load_h36m_test_set(h36m_dir, count=4)
    methods = {**prediction.baseline_methods(), "model": benchmark.engine_method(model, frame_time=0.04)}
    scores = prediction.evaluate_h36m(test_set, methods, progress=False)
    assert set(scores["model"]) == set(test_set.actions) and len(test_set.actions) >= 10
    errors = [value for action in scores["model"].values() for value in action["mpjpe"].values()]
    assert np.isfinite(errors).all() and min(errors) > 0
