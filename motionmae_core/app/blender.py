"""What the command line does in Blender, found through the ``motionmae.blender`` entry points that
pyproject.toml declares (blender_addon/blender_jobs.py), so that the core never imports bpy or the add-on:
a .blend of a filled take, Blender's own Bezier keys as a baseline, and the add-on's fill timed end to end."""

from __future__ import annotations

import os
import tempfile
from importlib.metadata import entry_points

GROUP = "motionmae.blender"


def blender_function(name: str):
    """The add-on's function ``name`` (``write_blend``, ``bezier_between_keys`` or ``time_fill``); raises
    ImportError, saying why, where bpy, the add-on or the installed entry points are missing."""
    points = entry_points(group=GROUP, name=name)
    if not points:
        raise ImportError(f"no {GROUP} entry point {name!r}: install the project (pip install -e .)")
    # a throwaway Blender configuration, set before bpy is first imported: a job must not touch the user's
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="motionmae-blender-"))
    return next(iter(points)).load()
