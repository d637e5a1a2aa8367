"""Headless batch use: fill an armature's gaps (or continue its motion) in a .blend or BVH file.

    python -m blender_addon.batch fill in.blend -o out.blend --armature Name
    python -m blender_addon.batch fill take.bvh -o take.blend --keys-every 10
    python -m blender_addon.batch predict in.blend --in-place --frames 30
    python -m blender_addon.batch fill prop.blend -o out.blend --interpolation

Runs on the ``bpy`` module (or ``blender --background --python-expr`` with
the add-on on the path), with the shipped model unless ``--model`` names
another file or ``--interpolation`` asks for spline interpolation between keys
(the add-on's model-free method), which works on any rig. A BVH file is imported with Blender's own importer.
The result is saved as a .blend through a temporary file in the target
folder that is read back and only then renamed into place, so a failed save
(a full disk) or an interrupted run (SIGTERM) never leaves a broken file or
a temporary one, and the input is never overwritten unless ``--in-place``.
Everything is checked before the work starts; a refusal is one line on
stderr and exit status 1 (2 for a bad option, 128 + n for signal n).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

import bpy
import numpy as np

from . import fill, keys, register, unregister
from .core import bvh, stopping

# how a .blend file starts: uncompressed, zstd-compressed (Blender 3.0 and later), gzip-compressed (older)
BLEND_MAGICS = (b"BLENDER", b"\x28\xb5\x2f\xfd", b"\x1f\x8b")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive number (1 or more)")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m blender_addon.batch", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name, help_text in (("fill", "fill the gaps between keys"), ("predict", "continue after the last key")):
        command = commands.add_parser(name, help=help_text)
        command.add_argument("input", type=Path, help="a .blend file, or a .bvh file to import")
        output = command.add_mutually_exclusive_group(required=True)
        output.add_argument("-o", "--output", type=Path, help="the .blend file to write")
        output.add_argument("--in-place", action="store_true", help="overwrite the input .blend file")
        command.add_argument("--armature", help="the armature object (default: the only one in the file)")
        method = command.add_mutually_exclusive_group()
        method.add_argument("--model", default="", help="exported weights (default: the shipped model)")
        method.add_argument(
            "--interpolation",
            action="store_true",
            help="spline interpolation between keys instead of the model: works on any rig, no bone map needed",
        )
        command.add_argument("--key-step", type=_positive_int, default=1, help="key every n-th frame only (default 1)")
        command.add_argument("--selected-bones-only", action="store_true", help="write keys on selected bones only")
        command.add_argument(
            "--keys-every",
            type=_positive_int,
            help="first delete every key except those on every n-th frame (for mocap input)",
        )
        if name == "fill":
            command.add_argument("--scope", choices=[scope.lower() for scope in fill.SCOPES], default="all")
        else:
            command.add_argument(
                "--frames", type=_positive_int, default=30, help="how many frames to predict (default 30)"
            )
    return parser


def _check_input(path: Path) -> None:
    """Refuses an input that is missing, unreadable, or not what its name says, before Blender reads it."""
    if not path.exists():
        raise fill.MotionMAEError(f"{path}: no such file")
    if not path.is_file():
        raise fill.MotionMAEError(f"{path}: a folder, not a file")
    suffix = path.suffix.lower()
    if suffix not in (".blend", ".bvh"):
        raise fill.MotionMAEError(f"{path}: not a .blend or .bvh file")
    try:
        with open(path, "rb") as file:
            head = file.read(7)
    except OSError as error:
        raise fill.MotionMAEError(f"{path}: cannot be read ({error.strerror or error})") from None
    if suffix == ".blend" and not head.startswith(BLEND_MAGICS):
        raise fill.MotionMAEError(f"{path}: not a .blend file (it does not start as one)")
    if suffix == ".bvh":
        try:  # the project's reader names the line at fault, where Blender's importer raises IndexError & co.
            bvh.parse_bvh(path)
        except ValueError as error:
            raise fill.MotionMAEError(str(error)) from None


def _check_output(path: Path) -> None:
    """Refuses a target that could not be saved (a missing or read-only folder, a folder in the way, not .blend)."""
    if path.suffix.lower() != ".blend":
        raise fill.MotionMAEError(f"{path}: the result is a .blend file; give the output a .blend name")
    if path.is_dir():
        raise fill.MotionMAEError(f"{path}: a folder of that name is in the way")
    folder = path.parent
    if not folder.is_dir():
        problem = "does not exist" if not folder.exists() else "is a file, not a folder"
        raise fill.MotionMAEError(f"cannot save {path}: {folder} {problem}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise fill.MotionMAEError(f"cannot save {path}: folder {folder} is not writable")


def _blender_reason(error: Exception) -> str:
    """The telling line of an operator's error: Blender wraps an importer's traceback in a RuntimeError."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip() and not line.startswith("Location:")]
    reason = lines[-1] if lines else type(error).__name__
    return reason.removeprefix("Error: ")


def _load(path: Path) -> None:
    if path.suffix.lower() == ".blend":
        try:
            bpy.ops.wm.open_mainfile(filepath=str(path))
        except RuntimeError as error:  # e.g. a truncated file: "Missing DNA block"
            raise fill.MotionMAEError(f"{path}: Blender cannot open it ({_blender_reason(error)})") from None
    else:
        import addon_utils  # Blender's, importable once bpy is

        bpy.ops.wm.read_factory_settings(use_empty=True)
        addon_utils.enable("io_anim_bvh")
        try:
            bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True, update_scene_duration=True)
        except (RuntimeError, ValueError, IndexError, UnicodeDecodeError) as error:
            raise fill.MotionMAEError(f"{path}: Blender's BVH importer failed ({_blender_reason(error)})") from None


def _armature(name: str | None):
    armatures = [obj for obj in bpy.data.objects if obj.type == "ARMATURE"]
    if name is not None:
        matches = [obj for obj in armatures if obj.name == name]
        if not matches:
            known = ", ".join(obj.name for obj in armatures) or "none"
            raise fill.MotionMAEError(f"No armature named '{name}' (armatures in the file: {known})")
        return matches[0]
    if len(armatures) != 1:
        known = ", ".join(obj.name for obj in armatures) or "none"
        raise fill.MotionMAEError(f"Name the armature with --armature (armatures in the file: {known})")
    return armatures[0]


def _keep_keys_every(armature, step: int, style: keys.KeyStyle) -> None:
    fcurves = keys.action_fcurves(armature)
    if fcurves is None:
        return
    frames = np.concatenate([channels.keyed_frames() for channels in _all_channels(armature, fcurves)])
    if len(frames):
        keys.keep_keys(fcurves, np.arange(frames.min(), frames.max() + 1, step), style)


def _all_channels(armature, fcurves):
    for pose_bone in armature.pose.bones:
        for property_name in ("location", keys.rotation_property(pose_bone)):
            yield keys.bone_channels(fcurves, pose_bone, property_name)


@contextlib.contextmanager
def _addon_registered():
    """The bone map saved with an armature is the add-on's property: without the add-on enabled
    (the bpy module), the command registers it for the run, or the saved map would go unread."""
    if "motionmae_bone_map" in bpy.types.Armature.bl_rna.properties:
        yield
        return
    register()
    try:
        yield
    finally:
        unregister()


def _save(path: Path) -> None:
    """Saves the open file as ``path`` through a temporary file beside it, read back before it replaces ``path``."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with stopping.signals_raise("nothing was saved"):
            try:
                _save_mainfile(temporary)
            except RuntimeError as error:  # e.g. no space left on the disk
                raise fill.MotionMAEError(f"cannot save {path}: {_blender_reason(error)}") from None
            _check_saved(temporary, path)
            os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
        Path(f"{temporary}@").unlink(missing_ok=True)  # Blender's own temporary file, should its save stop half-way


def _save_mainfile(path: Path) -> None:
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)


def _check_saved(temporary: Path, path: Path) -> None:
    """Blender's save can leave a short file without an error (a full disk): read it back whole."""
    failed = f"saving {path} failed (a full disk?); {path.name} is left as it was"
    if not temporary.is_file() or temporary.stat().st_size == 0:
        raise fill.MotionMAEError(f"{failed}: nothing was written")
    with open(temporary, "rb") as file:
        if not file.read(7).startswith(BLEND_MAGICS):
            raise fill.MotionMAEError(f"{failed}: what was written is not a .blend file")
    try:
        with bpy.data.libraries.load(str(temporary)):  # reads the file to its end; links nothing
            pass
    except OSError as error:
        raise fill.MotionMAEError(f"{failed}: {_blender_reason(error)}") from None


def run(args: argparse.Namespace) -> fill.FillReport:
    target = args.input if args.in_place else args.output
    if args.in_place and args.input.suffix.lower() != ".blend":
        raise fill.MotionMAEError(f"--in-place needs a .blend input, not {args.input}")
    if not args.in_place and target.resolve() == args.input.resolve():
        raise fill.MotionMAEError(f"{target} is the input file; pass --in-place to overwrite it")
    _check_input(args.input)
    _check_output(target)
    if args.model and not Path(args.model).is_file():  # the add-on's own message speaks of its preferences
        raise fill.MotionMAEError(f"{args.model}: no such model file")
    method = fill.resolve_method(args.model, use_model=not args.interpolation)
    with _addon_registered():
        _load(args.input)
        armature = _armature(args.armature)
        scene = bpy.context.scene
        style = keys.KeyStyle.from_preferences(bpy.context.preferences)
        if args.keys_every:
            _keep_keys_every(armature, args.keys_every, style)
        options = dict(selected_bones_only=args.selected_bones_only, key_step=args.key_step, method=method, style=style)
        if args.command == "fill":
            report = fill.fill_gaps(armature, scene, scope=args.scope.upper(), **options)
        else:
            report = fill.predict_continuation(armature, scene, num_frames=args.frames, **options)
        _save(target)
    return report


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        report = run(args)
    except fill.MotionMAEError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except stopping.Stopped as stop:
        print(f"error: {stop}", file=sys.stderr)
        return 128 + stop.signal_number
    print(f"{report.message()}; saved {args.input if args.in_place else args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
