"""motionmae_core's torch-free folders (motion/, runtime/), wherever they live.

The built extension carries a copy of them in ``motionmae_core/`` next to
this file (see build_addon.py), imported relative to the add-on's own
package (e.g. ``bl_ext.user_default.motionmae.motionmae_core``), so it never
clashes with another install. Run from the repository, the add-on uses the
installed ``motionmae_core`` package instead.
"""

from __future__ import annotations

from pathlib import Path

if (Path(__file__).parent / "motionmae_core").is_dir():  # the built extension
    from .motionmae_core import runtime
    from .motionmae_core.motion import bone_names, bvh, engine, retarget, rig_fill, rotations, skeleton, stopping
else:
    from motionmae_core import runtime
    from motionmae_core.motion import bone_names, bvh, engine, retarget, rig_fill, rotations, skeleton, stopping

__all__ = [
    "bone_names",
    "bvh",
    "engine",
    "retarget",
    "rig_fill",
    "rotations",
    "runtime",
    "skeleton",
    "stopping",
]
