"""Data-parallel training: two CPU processes under torchrun (DDP over gloo) for a few steps."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from motionmae_core.model.checkpoint import load_checkpoint, load_model
from motionmae_core.training import stages
from motionmae_core.training.loop import TrainingConfig
from tests.training.test_training import CLIPS


@pytest.mark.real_data
@pytest.mark.slow
def test_two_processes_pretrain_with_the_phase_loss(bandai_dir, tmp_path, monkeypatch):
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in CLIPS:
        (clips / name).symlink_to(bandai_dir / name)
    monkeypatch.setenv("MOTIONMAE_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run"
    stages.train_phase_module(clips, out, size="tiny", settings=TrainingConfig(steps=5, window_offset=20))
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}

    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    command += ["-m", "motionmae_core.training", "pretrain", "--data", str(clips), "--out", str(out)]
    command += ["--phase", str(out / "pae.pt"), "--size", "tiny", "--steps", "4", "--batch-size", "2"]
    command += ["--validate-every", "2", "--checkpoint-every", "2"]
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]

    checkpoint = load_checkpoint(out / "pretrain.pt")
    assert checkpoint["training"]["step"] == 4
    assert checkpoint["training"]["processes"] == 2
    # one process logs: each validation once
    log = [json.loads(line) for line in (out / "pretrain-log.jsonl").read_text().splitlines()]
    assert [entry["step"] for entry in log if "l2p_15" in entry] == [2, 4]
    assert not [path for path in out.iterdir() if ".tmp" in path.name]
    assert load_model(out / "pretrain.pt").config.decoder == "K+P"
