"""motionmae_core's torch-free modules, wherever they live.

The built extension carries a copy of them in ``motionmae_core/`` next to
this file (see build_addon.py), imported relative to the add-on's own
package (e.g. ``bl_ext.user_default.motionmae.motionmae_core``), so it never
clashes with another install. Run from the repository, the add-on uses the
installed ``motionmae_core`` package instead.
"""

from __future__ import annotations

import importlib
from pathlib import Path

_VENDORED = (Path(__file__).parent / "motionmae_core").is_dir()
PACKAGE = f"{__package__}.motionmae_core" if _VENDORED else "motionmae_core"

bone_names = importlib.import_module(f"{PACKAGE}.bone_names")
engine = importlib.import_module(f"{PACKAGE}.engine")
retarget = importlib.import_module(f"{PACKAGE}.retarget")
rotations = importlib.import_module(f"{PACKAGE}.rotations")
skeleton = importlib.import_module(f"{PACKAGE}.skeleton")

shipped_weights = engine.shipped_model_path


def load_model(path: Path):
    """A model the engine can run, from exported weights, through the torch-free runtime."""
    runtime = importlib.import_module(f"{PACKAGE}.runtime")
    return runtime.load_model(path)
