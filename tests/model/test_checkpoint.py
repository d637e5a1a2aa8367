"""Checkpoints: one file, a safe loader, identical outputs after a round trip, clear errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from motionmae_core.model import masking
from motionmae_core.model.checkpoint import (
    FORMAT,
    CheckpointError,
    load_checkpoint,
    load_model,
    phase_model_from_checkpoint,
    save_checkpoint,
)
from tests.model.test_model import FRAMES, make_model, smooth_motion


@pytest.fixture
def saved(tmp_path):
    model, phase_model = make_model("K+P")
    with torch.no_grad():
        phase_model.curve_std.mul_(3.0)  # statistics that differ from the defaults must come back too
    optimizer = torch.optim.Adam(model.parameters())
    path = save_checkpoint(
        tmp_path / "model.pt",
        model.config,
        model.skeleton,
        {"stage": "finetune", "step": 7, "seed": 3, "data": {"dataset": "synthetic"}},
        model,
        phase_model,
        optimizer,
    )
    return path, model, phase_model


def test_round_trip_gives_identical_outputs(saved):
    path, model, phase_model = saved
    loaded = load_model(path)
    assert not loaded.training
    assert loaded.config == model.config
    assert loaded.skeleton.names == model.skeleton.names
    assert np.array_equal(loaded.skeleton.parents, model.skeleton.parents)
    assert np.array_equal(loaded.skeleton.offsets, model.skeleton.offsets)
    root, quaternions = smooth_motion(2)
    known, _ = masking.finetune_mask(2, FRAMES, 21, generator=torch.Generator().manual_seed(0))
    expected = model.complete(root, quaternions, known)
    actual = loaded.complete(root, quaternions, known)
    assert torch.equal(expected[0], actual[0]) and torch.equal(expected[1], actual[1])

    loaded_phase = phase_model_from_checkpoint(load_checkpoint(path), path)
    windows = torch.randn(3, 63, phase_model.config.window)
    assert torch.equal(loaded_phase.reconstruction_loss(windows), phase_model.reconstruction_loss(windows))


def test_checkpoint_holds_only_plain_data_with_metadata(saved):
    path, _, _ = saved
    checkpoint = torch.load(path, weights_only=True)
    assert checkpoint["format"] == FORMAT and checkpoint["version"] == 3
    assert checkpoint["training"]["stage"] == "finetune" and checkpoint["training"]["step"] == 7
    assert checkpoint["skeleton"]["names"][0] == "joint0"
    assert set(checkpoint["statistics"]) == {"features", "phase"}
    assert "optimizer" in checkpoint and checkpoint["optimizer"]["param_groups"]
    # the model's weights by parameter name, the names a numpy runtime looks up
    assert "blocks.0.temporal_attention.query.weight" in checkpoint["model"]
    assert "ik_block.4.weight" in checkpoint["model"]
    assert not any(name.startswith("phase") for name in checkpoint["model"])


def test_a_phase_only_checkpoint_has_no_model(tmp_path):
    model, phase_model = make_model("K+P")
    path = save_checkpoint(tmp_path / "pae.pt", model.config, model.skeleton, {"stage": "pae"}, phase_model=phase_model)
    assert phase_model_from_checkpoint(load_checkpoint(path), path).config == phase_model.config
    with pytest.raises(CheckpointError, match="pae.pt: holds no model weights"):
        load_model(path)


def test_missing_file_is_a_checkpoint_error(tmp_path):
    with pytest.raises(CheckpointError, match="nothing.pt: no such checkpoint file"):
        load_model(tmp_path / "nothing.pt")


def test_not_a_checkpoint(tmp_path):
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="notes.pt: not a readable MotionMAE checkpoint"):
        load_model(text)
    state_dict = tmp_path / "state_dict.pt"
    torch.save({"weight": torch.zeros(3)}, state_dict)
    with pytest.raises(CheckpointError, match="state_dict.pt: not a MotionMAE checkpoint"):
        load_model(state_dict)


def test_truncated_file(saved, tmp_path):
    path, _, _ = saved
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated.pt: not a readable"):
        load_model(truncated)


def test_wrong_version(saved, tmp_path):
    path, _, _ = saved
    checkpoint = torch.load(path, weights_only=True)
    checkpoint["version"] = 99
    torch.save(checkpoint, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="future.pt: checkpoint format version 99;"):
        load_checkpoint(tmp_path / "future.pt")
    checkpoint["version"] = 2
    torch.save(checkpoint, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="old.pt: checkpoint format version 2, trained for an older first guess"):
        load_checkpoint(tmp_path / "old.pt")


def test_damaged_weights(saved, tmp_path):
    path, _, _ = saved
    checkpoint = torch.load(path, weights_only=True)
    del checkpoint["model"]["norm.weight"]
    torch.save(checkpoint, tmp_path / "damaged.pt")
    with pytest.raises(CheckpointError, match="damaged.pt: damaged checkpoint, model weights do not load"):
        load_model(tmp_path / "damaged.pt")


class _Payload:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_a_file_that_would_run_code_is_refused(tmp_path, capsys):
    path = tmp_path / "evil.pt"
    with open(path, "wb") as file:
        pickle.dump({"format": FORMAT, "version": 1, "payload": _Payload()}, file, protocol=2)
    with pytest.raises(CheckpointError, match="evil.pt: not a readable"):
        load_model(path)
    assert "this must never run" not in capsys.readouterr().out


def test_saving_without_optimizer_keeps_the_model(tmp_path):
    import torch

    from motionmae_core.model import MotionMAE, model_config
    from motionmae_core.model.checkpoint import load_checkpoint, load_model, save_checkpoint, save_without_optimizer
    from motionmae_core.motion.skeleton import Skeleton

    skeleton = Skeleton(("Hips", "Spine"), [-1, 0], [[0, 0, 0], [0, 10, 0]])
    config = model_config("tiny", decoder="K")
    model = MotionMAE(config, skeleton)
    optimizer = torch.optim.Adam(model.parameters())
    source = save_checkpoint(tmp_path / "full.pt", config, skeleton, {"stage": "finetune"}, model, None, optimizer)
    target = save_without_optimizer(source, tmp_path / "release.pt")
    assert load_checkpoint(target)["optimizer"] is None
    released = load_model(target)
    for name, value in model.state_dict().items():
        assert torch.equal(released.state_dict()[name], value)


def test_averaging_two_fine_tunings_mixes_their_weights_by_the_share(saved, tmp_path):
    """``motionmae train average``: a weight-space ensemble of a model and a fine-tuning of it."""
    from click.testing import CliRunner

    from motionmae_core.training.commands import train_commands

    path, model, phase_model = saved
    tuned = make_model("K+P")[0]
    tuned.load_state_dict(model.state_dict())
    with torch.no_grad():
        for parameter in tuned.parameters():
            parameter.add_(0.1)
    second = save_checkpoint(tmp_path / "tuned.pt", tuned.config, tuned.skeleton, {"stage": "finetune"}, tuned)
    target = tmp_path / "average.pt"
    result = CliRunner().invoke(
        train_commands, ["average", str(path), str(second), "--share", "0.25", "--out", str(target)]
    )
    assert result.exit_code == 0, result.output
    averaged = load_model(target)
    for name, value in averaged.state_dict().items():
        expected = 0.75 * model.state_dict()[name] + 0.25 * tuned.state_dict()[name]
        torch.testing.assert_close(value, expected if value.is_floating_point() else tuned.state_dict()[name])
    record = load_checkpoint(target)["training"]
    assert record["stage"] == "average" and record["average"]["share"] == 0.25

    other = make_model("K")[0]  # another decoder: another model, whose weights mean something else
    third = save_checkpoint(tmp_path / "other.pt", other.config, other.skeleton, {"stage": "finetune"}, other)
    result = CliRunner().invoke(
        train_commands, ["average", str(path), str(third), "--share", "0.5", "--out", str(target)]
    )
    assert result.exit_code != 0 and "differ in config" in result.output
