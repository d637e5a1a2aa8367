"""Bad input never becomes a bad file: every refusal is a message and a non-zero exit, and no file changes.

Each case runs a command (``motionmae fill / pack / bench`` through click's runner, the batch command
through ``batch.main``) on a tiny hand-made take, then checks the message, the exit status and that
the output folder holds exactly what it held before. Tests run as root, for whom no folder is
read-only: a read-only folder is simulated by ``os.access``, a missing or impossible one is a path
under a regular file.
"""

import errno
import hashlib
import json
import os
import signal

import numpy as np
import pytest
from click.testing import CliRunner

from motionmae_core.app import fill_job
from motionmae_core.app.cli import main
from motionmae_core.data import windows
from motionmae_core.evaluation import benchmark

NUM_FRAMES = 30


def tiny_take(num_frames: int = NUM_FRAMES, frame_time: str = "0.0333333") -> str:
    """A two-joint take, a little motion on every channel."""
    lines = [
        "HIERARCHY",
        "ROOT Hips",
        "{",
        "\tOFFSET 0 0 0",
        "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "\tJOINT Chest",
        "\t{",
        "\t\tOFFSET 0 10 0",
        "\t\tCHANNELS 3 Zrotation Xrotation Yrotation",
        "\t\tEnd Site",
        "\t\t{",
        "\t\t\tOFFSET 0 5 0",
        "\t\t}",
        "\t}",
        "}",
        "MOTION",
        f"Frames: {num_frames}",
        f"Frame Time: {frame_time}",
    ]
    lines += [f"{t} 90 {t / 2} {t} {2 * t} 0 {3 * t} {t} {t / 3}" for t in range(num_frames)]
    return "\n".join(lines) + "\n"


FIRST_FRAME_LINE = 19  # line of frame 0 in tiny_take


def snapshot(folder):
    """Every file under ``folder`` (hidden ones included) with a digest of its bytes."""
    return {
        str(path.relative_to(folder)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


@pytest.fixture
def filled_before(tmp_path):
    """A take filled once: its output folder holds a good result a bad run must leave alone."""
    take = tmp_path / "take.bvh"
    take.write_text(tiny_take())
    output = tmp_path / "out"
    result = CliRunner().invoke(main, ["fill", str(take), "--interpolation", "--keys", "every:5", "-o", str(output)])
    assert result.exit_code == 0, result.output
    return take, output, snapshot(output)


def fill(take, output, *options):
    return CliRunner().invoke(main, ["fill", str(take), "--interpolation", "-o", str(output), *options])


def replace_line(text: str, line: int, new: str) -> str:
    lines = text.splitlines()
    lines[line - 1] = new
    return "\n".join(lines) + "\n"


GOOD = tiny_take()
BAD_TAKES = {
    # (the take's text, the line the message names, words it says)
    "nan in frame 0": (
        replace_line(GOOD, FIRST_FRAME_LINE, "0 90 0 nan 0 0 0 0 0"),
        FIRST_FRAME_LINE,
        "frame 0, channel Zrotation of joint 'Hips': 'nan' is not a finite number",
    ),
    "inf in the last frame": (
        replace_line(GOOD, FIRST_FRAME_LINE + NUM_FRAMES - 1, "29 90 14.5 29 58 0 87 29 inf"),
        FIRST_FRAME_LINE + NUM_FRAMES - 1,
        f"frame {NUM_FRAMES - 1}, channel Yrotation of joint 'Chest': 'inf' is not a finite number",
    ),
    "nan in an OFFSET": (replace_line(GOOD, 8, "\t\tOFFSET 0 nan 0"), 8, "OFFSET Y must be a finite number"),
    "Frames: 0": (tiny_take(0), 17, "'Frames: 0': the file holds no motion"),
    **{
        f"Frame Time: {value}": (tiny_take(frame_time=value), 18, f"frame time {value} s is not a frame rate")
        for value in ("inf", "nan", "1e-300", "0", "-0.0333")
    },
}


@pytest.mark.parametrize("case", BAD_TAKES)
def test_fill_refuses_a_bad_take_and_leaves_the_earlier_output(filled_before, case):
    take, output, before = filled_before
    text, line, words = BAD_TAKES[case]
    take.write_text(text)  # the same name: the refused run would write over the earlier result
    result = fill(take, output, "--keys", "every:5")
    assert result.exit_code == 1
    assert f"Error: {take}, line {line}: {words}" in result.output
    assert snapshot(output) == before


def test_keys_may_be_listed_with_spaces(tmp_path):
    take = tmp_path / "take.bvh"
    take.write_text(GOOD)
    assert np.flatnonzero(fill_job.known_frames_from_spec(" 0, 10 ,29 ", NUM_FRAMES)).tolist() == [0, 10, 29]
    result = fill(take, tmp_path / "out", "--keys", "0, 10, 29")
    assert result.exit_code == 0, result.output
    assert f"filled 27 of {NUM_FRAMES} frames" in result.output


def test_fill_refuses_an_output_folder_it_cannot_write(tmp_path, monkeypatch):
    take = tmp_path / "take.bvh"
    take.write_text(GOOD)
    (tmp_path / "a_file").write_text("not a folder")
    before = snapshot(tmp_path)
    result = fill(take, tmp_path / "a_file" / "out")
    assert result.exit_code == 1
    assert f"cannot write into {tmp_path / 'a_file' / 'out'}: {tmp_path / 'a_file'} is a file, not a folder" in (
        result.output
    )
    monkeypatch.setattr(fill_job.os, "access", lambda path, mode: not mode & os.W_OK)  # root writes anywhere: pretend
    result = fill(take, tmp_path / "new" / "out")
    assert result.exit_code == 1 and f"{tmp_path} is not writable" in result.output
    assert snapshot(tmp_path) == before and not (tmp_path / "new").exists()


def write_half(real_write):
    """A write that stops half-way, as on a full disk, without an error."""

    def write(path, motion):
        real_write(path, motion)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    return write


def test_a_short_write_leaves_the_earlier_output(filled_before, monkeypatch):
    take, output, before = filled_before
    monkeypatch.setattr(fill_job, "write_bvh", write_half(fill_job.write_bvh))
    result = fill(take, output)
    assert result.exit_code == 1
    assert "Error: writing the filled BVH failed (a full disk?)" in result.output
    assert snapshot(output) == before


def test_a_failed_plot_leaves_the_earlier_output(filled_before, monkeypatch):
    take, output, before = filled_before

    def no_space(path, *args, **kwargs):
        open(path, "wb").close()
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(fill_job, "plot_fill", no_space)
    result = fill(take, output)
    assert result.exit_code == 1 and "No space left on device" in result.output
    assert snapshot(output) == before


def test_sigterm_while_writing_removes_what_was_half_written(filled_before, monkeypatch):
    take, output, before = filled_before

    def write_then_stop(path, motion):
        path.write_text("HIERARCHY\nROOT Hi")
        os.kill(os.getpid(), signal.SIGTERM)  # the handler raises at the next Python line, inside this write

    monkeypatch.setattr(fill_job, "write_bvh", write_then_stop)
    result = fill(take, output)
    assert result.exit_code == 128 + signal.SIGTERM
    assert "stopped by SIGTERM; nothing was written" in result.output
    assert snapshot(output) == before
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is the job's only while it writes


@pytest.mark.blender
def test_a_truncated_blend_save_leaves_the_earlier_output(bpy_module, filled_before, monkeypatch):
    from blender_addon import blender_jobs

    take, output, before = filled_before
    blend = (output / "take_filled.blend").read_bytes()
    for written, words in ((blend[: len(blend) // 2], "Blender cannot read it back"), (b"", "empty or not a .blend")):
        monkeypatch.setattr(blender_jobs, "save_blend", lambda path, written=written: path.write_bytes(written))
        result = fill(take, output)
        assert result.exit_code == 1
        assert "Error: saving take_filled.blend failed (a full disk?)" in result.output and words in result.output
        assert snapshot(output) == before


# --- motionmae pack and motionmae bench ---


@pytest.fixture
def bandai_folder(tmp_path, monkeypatch):
    """Two tiny takes named the Bandai-Namco-2 way, one in each split; the clip cache kept in tmp_path."""
    monkeypatch.setenv("MOTIONMAE_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "data"
    folder.mkdir()
    for number in (1, 5):  # 5: the test split
        (folder / f"dataset-2_walk_normal_{number:03d}.bvh").write_text(tiny_take(80))
    return folder


def test_pack_refuses_a_take_with_nan(bandai_folder, tmp_path):
    take = bandai_folder / "dataset-2_walk_normal_001.bvh"
    take.write_text(replace_line(take.read_text(), FIRST_FRAME_LINE + 3, "3 90 nan 3 6 0 9 3 1"))
    result = CliRunner().invoke(main, ["pack", str(bandai_folder), str(tmp_path / "train.npz")])
    assert result.exit_code == 1
    assert f"Error: {take}, line {FIRST_FRAME_LINE + 3}: frame 3, channel Zposition of joint 'Hips'" in result.output
    assert not (tmp_path / "train.npz").exists()


def test_pack_refuses_a_naming_scheme_for_human36m(bandai_folder, tmp_path):
    result = CliRunner().invoke(
        main,
        ["pack", str(bandai_folder), str(tmp_path / "h36m.npz"), "--onto", str(bandai_folder), "--dataset", "bandai"],
    )
    assert result.exit_code == 2 and "with --onto, DATA_DIR is Human3.6M's" in result.output, result.output
    assert not (tmp_path / "h36m.npz").exists()


def test_pack_refuses_a_folder_it_cannot_write_before_reading(bandai_folder, tmp_path, monkeypatch):
    (tmp_path / "a_file").write_text("")
    cases = {
        tmp_path / "a_file" / "train.npz": f"{tmp_path / 'a_file'} is a file, not a folder",
        tmp_path / "a_file" / "sub" / "train.npz": f"{tmp_path / 'a_file'} is a file, not a folder",
        tmp_path / "data": "is a directory",  # click's own check
    }
    monkeypatch.setattr(windows, "write_clip_pack", lambda *args: pytest.fail("read the data before refusing"))
    before = snapshot(tmp_path)
    for pack, words in cases.items():
        result = CliRunner().invoke(main, ["pack", str(bandai_folder), str(pack)])
        assert result.exit_code == 2 and words in result.output, result.output
    monkeypatch.setattr("motionmae_core.app.cli.os.access", lambda path, mode: not mode & os.W_OK)
    result = CliRunner().invoke(main, ["pack", str(bandai_folder), str(tmp_path / "new" / "train.npz")])
    assert result.exit_code == 2 and f"cannot write {tmp_path / 'new' / 'train.npz'}: {tmp_path} is not writable" in (
        result.output
    )
    assert snapshot(tmp_path) == before


def test_a_short_pack_write_leaves_the_earlier_pack(bandai_folder, tmp_path, monkeypatch):
    pack = tmp_path / "packs" / "train.npz"  # a missing folder is made, as ``fill -o`` makes one
    result = CliRunner().invoke(main, ["pack", str(bandai_folder), str(pack)])
    assert result.exit_code == 0, result.output
    assert [path.name for path in pack.parent.iterdir()] == ["train.npz"]
    before = snapshot(tmp_path)
    real_write = windows.write_clip_pack

    def write_half(data_dir, path, *args):
        real_write(data_dir, path, *args)
        path.write_bytes(path.read_bytes()[:200])
        return path

    monkeypatch.setattr(windows, "write_clip_pack", write_half)
    result = CliRunner().invoke(main, ["pack", str(bandai_folder), str(pack)])
    assert result.exit_code == 1 and "Error: writing the pack failed (a full disk?)" in result.output
    assert snapshot(tmp_path) == before


def test_bench_refuses_a_json_path_it_cannot_write_before_running(bandai_folder, tmp_path, monkeypatch):
    monkeypatch.setattr(benchmark, "run_benchmark", lambda *args: pytest.fail("ran the benchmark before refusing"))
    (tmp_path / "a_file").write_text("")
    json_path = tmp_path / "a_file" / "no" / "a.json"
    result = CliRunner().invoke(main, ["bench", "--data", str(bandai_folder), "--json", str(json_path)])
    assert result.exit_code == 2
    assert f"cannot write {json_path}: {tmp_path / 'a_file'} is a file, not a folder" in result.output


def test_bench_json_goes_into_a_new_folder_and_never_holds_nan(bandai_folder, tmp_path, monkeypatch):
    json_path = tmp_path / "scores" / "bn2.json"
    result = CliRunner().invoke(main, ["bench", "--data", str(bandai_folder), "--json", str(json_path)])
    assert result.exit_code == 0, result.output
    assert set(json.loads(json_path.read_text())) == {"zero_velocity", "interpolation"}
    before = snapshot(tmp_path / "scores")
    scores = {"interpolation": {metric: {"5": float("nan")} for metric in benchmark.METRICS}}
    monkeypatch.setattr(
        benchmark, "run_benchmark", lambda *args: benchmark.BenchmarkResult("mib", "bandai", "data", 1, 1, scores)
    )
    result = CliRunner().invoke(main, ["bench", "--data", str(bandai_folder), "--json", str(json_path)])
    assert result.exit_code == 1 and f"Error: not writing {json_path}: the scores hold nan or inf" in result.output
    assert snapshot(tmp_path / "scores") == before


def test_bench_refuses_a_take_with_nan(bandai_folder, tmp_path):
    take = bandai_folder / "dataset-2_walk_normal_005.bvh"
    take.write_text(replace_line(take.read_text(), FIRST_FRAME_LINE + 70, "70 90 35 70 inf 0 210 70 1"))
    result = CliRunner().invoke(main, ["bench", "--data", str(bandai_folder), "--json", str(tmp_path / "a.json")])
    assert result.exit_code == 1
    assert f"Error: {take}, line {FIRST_FRAME_LINE + 70}: frame 70, channel Xrotation" in result.output
    assert "nan" not in result.output.replace("'inf'", "") and not (tmp_path / "a.json").exists()


# --- the batch command (python -m blender_addon.batch) ---


@pytest.fixture
def batch(bpy_module):
    from blender_addon import batch

    return batch


@pytest.fixture
def batch_folder(tmp_path):
    """A take to fill and an earlier result the refused runs must leave alone."""
    (tmp_path / "take.bvh").write_text(GOOD)
    (tmp_path / "result.blend").write_bytes(b"BLENDER an earlier result")
    (tmp_path / "a_file").write_text("")
    return tmp_path


def run_batch(batch, capsys, *arguments):
    """batch.main on ``arguments``: (exit status, stderr)."""
    try:
        status = batch.main([str(argument) for argument in arguments])
    except SystemExit as exit_:  # argparse refuses an option by exiting
        status = exit_.code
    return status, capsys.readouterr().err


@pytest.mark.blender
def test_batch_refuses_outputs_it_cannot_write_before_the_work(batch, batch_folder, capsys, monkeypatch):
    folder, take = batch_folder, batch_folder / "take.bvh"
    (folder / "a_folder.blend").mkdir()
    cases = {
        folder / "out.txt": f"{folder / 'out.txt'}: the result is a .blend file; give the output a .blend name",
        folder / "missing" / "out.blend": f"cannot save {folder / 'missing' / 'out.blend'}: {folder / 'missing'} does",
        folder / "a_file" / "out.blend": f"{folder / 'a_file'} is a file, not a folder",
        folder / "a_folder.blend": f"{folder / 'a_folder.blend'}: a folder of that name is in the way",
    }
    monkeypatch.setattr(batch, "_load", lambda path: pytest.fail("loaded the input before refusing"))
    before = snapshot(folder)
    for output, words in cases.items():
        status, error = run_batch(batch, capsys, "fill", take, "-o", output, "--interpolation")
        assert status == 1 and words in error, error
    monkeypatch.setattr(batch.os, "access", lambda path, mode: not mode & os.W_OK)
    status, error = run_batch(batch, capsys, "fill", take, "-o", folder / "out.blend", "--interpolation")
    assert status == 1 and f"cannot save {folder / 'out.blend'}: folder {folder} is not writable" in error
    assert snapshot(folder) == before


@pytest.mark.blender
@pytest.mark.parametrize(
    "option, value", [("--keys-every", "0"), ("--keys-every", "-2"), ("--key-step", "0"), ("--key-step", "-1")]
)
def test_batch_refuses_steps_below_one(batch, batch_folder, capsys, option, value):
    before = snapshot(batch_folder)
    arguments = ["fill", batch_folder / "take.bvh", "-o", batch_folder / "result.blend", option, value]
    status, error = run_batch(batch, capsys, *arguments)
    assert status == 2 and f"argument {option}: {value} is not a positive number (1 or more)" in error
    status, error = run_batch(batch, capsys, "predict", batch_folder / "take.bvh", "--in-place", "--frames", value)
    assert status == 2 and f"argument --frames: {value} is not a positive number" in error
    assert snapshot(batch_folder) == before


@pytest.mark.blender
def test_batch_says_a_missing_model_file_is_missing(batch, batch_folder, capsys):
    before = snapshot(batch_folder)
    missing = batch_folder / "nope.npz"
    status, error = run_batch(
        batch, capsys, "fill", batch_folder / "take.bvh", "-o", batch_folder / "r.blend", "--model", missing
    )
    assert status == 1 and error.strip() == f"error: {missing}: no such model file"
    assert snapshot(batch_folder) == before


def bad_inputs(good_blend: bytes):
    """(file name, bytes or None for a folder, words the refusal says)."""
    return [
        ("folder.blend", None, "a folder, not a file"),
        ("text.blend", b"just some text\n", "not a .blend file (it does not start as one)"),
        ("cut.blend", good_blend[: len(good_blend) // 3], "Blender cannot open it (Loading"),
        ("short_line.bvh", replace_line(GOOD, FIRST_FRAME_LINE + 2, "2 90 1").encode(), "expected 9 values"),
        ("binary.bvh", b"\xff\xfe\x00\x81 not text", "line 1: not a BVH file"),
        ("nan.bvh", replace_line(GOOD, FIRST_FRAME_LINE, "0 90 0 nan 0 0 0 0 0").encode(), "is not a finite number"),
    ]


@pytest.mark.blender
def test_batch_refuses_bad_inputs_with_a_message(batch, batch_folder, capsys, monkeypatch):
    folder = batch_folder
    status, _ = run_batch(batch, capsys, "fill", folder / "take.bvh", "-o", folder / "good.blend", "--keys-every", "5",
                          "--interpolation")  # fmt: skip
    assert status == 0
    good_blend = (folder / "good.blend").read_bytes()
    for name, data, _ in bad_inputs(good_blend):
        path = folder / name
        if data is None:
            path.mkdir()
        else:
            path.write_bytes(data)
    before = snapshot(folder)
    for name, _, words in bad_inputs(good_blend):
        status, error = run_batch(
            batch, capsys, "fill", folder / name, "-o", folder / "result.blend", "--interpolation"
        )
        assert status == 1 and error.startswith(f"error: {folder / name}") and words in error, error
        assert "Traceback" not in error
    monkeypatch.setattr(batch, "open", _denied, raising=False)  # root reads any file: pretend it cannot
    status, error = run_batch(batch, capsys, "fill", folder / "take.bvh", "-o", folder / "result.blend")
    assert status == 1 and f"{folder / 'take.bvh'}: cannot be read (Permission denied)" in error
    assert snapshot(folder) == before


def _denied(path, *args):
    raise PermissionError(errno.EACCES, "Permission denied", str(path))


@pytest.mark.blender
def test_batch_keeps_the_old_file_when_the_save_is_short_or_fails(batch, batch_folder, capsys, monkeypatch):
    folder = batch_folder
    run = ["fill", folder / "take.bvh", "-o", folder / "result.blend", "--keys-every", "5", "--interpolation"]
    saves = {
        "cut": (lambda path: (batch.bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True),
                              path.write_bytes(path.read_bytes()[:5000])), "Missing DNA block"),
        "empty": (lambda path: path.write_bytes(b""), "nothing was written"),
        "garbage": (lambda path: path.write_bytes(b"\0" * 100), "what was written is not a .blend file"),
        "disk full": (lambda path: _raise(RuntimeError("Error: cannot write: No space left on device")),
                      "No space left on device"),
    }  # fmt: skip
    before = snapshot(folder)
    for name, (save, words) in saves.items():
        monkeypatch.setattr(batch, "_save_mainfile", save)
        status, error = run_batch(batch, capsys, *run)
        assert status == 1, name
        assert error.startswith("error: ") and words in error, error
        assert snapshot(folder) == before, name  # the old result, and no temporary file


def _raise(error):
    raise error


@pytest.mark.blender
def test_batch_sigterm_mid_save_removes_the_temporary_file(batch, batch_folder, capsys, monkeypatch):
    folder = batch_folder

    def save_then_stop(path):
        path.write_bytes(b"BLENDER half a file")
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(batch, "_save_mainfile", save_then_stop)
    before = snapshot(folder)
    status, error = run_batch(batch, capsys, "fill", folder / "take.bvh", "-o", folder / "result.blend",
                              "--keys-every", "5", "--interpolation")  # fmt: skip
    assert status == 128 + signal.SIGTERM and "stopped by SIGTERM; nothing was saved" in error
    assert snapshot(folder) == before
