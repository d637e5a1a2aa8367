"""What the command line does in Blender, found through the ``motionmae.blender`` entry points that
pyproject.toml declares (blender_addon/blender_jobs.py), so that the core never imports bpy or the add-on:
a .blend of a filled take, Blender's own Bezier keys as a baseline, and the add-on's fill timed end to end."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from importlib.metadata import entry_points

GROUP = "motionmae.blender"


def blender_function(name: str):
    """The add-on's function ``name`` (``write_blend``, ``bezier_between_keys`` or ``time_fill``); raises
    ImportError, saying why, where bpy, the add-on or the installed entry points are missing."""
    points = entry_points(group=GROUP, name=name)
    if not points:
        raise ImportError(f"no {GROUP} entry point {name!r}: install the project (pip install -e .)")
    use_a_throwaway_blender_configuration()
    return next(iter(points)).load()


def use_a_throwaway_blender_configuration() -> None:
    """Points Blender, before bpy is first imported, at an empty user configuration of its own that is removed
    when the process ends (unless BLENDER_USER_RESOURCES already names one): a job must not touch the user's,
    and a pipeline running many must not leave a folder behind for each."""
    if "BLENDER_USER_RESOURCES" in os.environ:
        return
    folder = tempfile.mkdtemp(prefix="motionmae-blender-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    os.environ["BLENDER_USER_RESOURCES"] = folder
