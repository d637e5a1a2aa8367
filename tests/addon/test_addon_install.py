"""The extension as users get it: the manifest, the built zip, and the zip installed into real Blender."""

import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import build_addon

REPO = Path(__file__).resolve().parents[2]

INSTALL = """
import json, sys
import bpy

bpy.ops.wm.read_factory_settings(use_empty=True)
result = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
addon = sys.modules[bpy.types.MOTIONMAE_OT_fill_gaps.__module__.rpartition(".")[0]]


def fcurves(obj):
    action = obj.animation_data.action
    return action.fcurves if hasattr(action, "fcurves") else action.layers[0].strips[0].channelbags[0].fcurves
"""

# a one-bone armature, which no model knows: Interpolation; the shipped model loads all the same
INSTALL_AND_RUN = (
    INSTALL
    + """
bpy.ops.object.armature_add()
bone = bpy.context.object.pose.bones[0]
bone.rotation_mode = "XYZ"
for frame, angle in ((1, 0.0), (11, 1.0)):
    bone.rotation_euler = (angle, 0.0, 0.0)
    bone.keyframe_insert("rotation_euler", frame=frame)
bpy.context.scene.motionmae.method = "INTERPOLATION"
filled = bpy.ops.motionmae.fill_gaps("EXEC_DEFAULT", True)
bpy.context.scene.motionmae.prediction_frames = 5
predicted = bpy.ops.motionmae.predict_continuation("EXEC_DEFAULT", True)
curve = fcurves(bpy.context.object).find('pose.bones["Bone"].rotation_euler', index=0)
print(json.dumps({
    "installed": sorted(result),
    "filled": sorted(filled),
    "predicted": sorted(predicted),
    "frames": [point.co[0] for point in curve.keyframe_points],
    "halfway": curve.evaluate(6.0),
    "module": sys.modules[bpy.types.MOTIONMAE_OT_fill_gaps.__module__].__file__,
    "weights": str(addon.core.runtime.shipped_model_path()),
    "window": addon.fill.resolve_method("").window_length,
    "torch": "torch" in sys.modules,
}))
"""
)

# a mocap take keyed on every 10th frame, filled with the method the panel starts with: the shipped model
INSTALL_AND_FILL_MOCAP = (
    INSTALL
    + """
import addon_utils
import numpy as np

addon_utils.enable("io_anim_bvh")
bpy.ops.import_anim.bvh(filepath=sys.argv[2], update_scene_fps=True)
armature = bpy.context.object
addon.keys.keep_keys(fcurves(armature), np.arange(1, 102, 10), addon.keys.KeyStyle())
method = bpy.context.scene.motionmae.method
filled = bpy.ops.motionmae.fill_gaps("EXEC_DEFAULT", True)
curve = fcurves(armature).find('pose.bones["UpperLeg_L"].rotation_euler', index=0)
print(json.dumps({
    "method": method,
    "filled": sorted(filled),
    "frames": [point.co[0] for point in curve.keyframe_points],
    "torch": "torch" in sys.modules,
}))
"""
)


def test_manifest_is_an_extension_for_blender_4_2_and_later():
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "motionmae" and manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(manifest["permissions"]) == {"files"}


def test_zip_holds_the_addon_and_the_torch_free_core(tmp_path):
    archive = build_addon.build(tmp_path)
    assert archive.name == "motionmae-0.1.0.zip"
    with zipfile.ZipFile(archive) as zip_file:
        names = set(zip_file.namelist())
        core_sources = {
            name: zip_file.read(name).decode()
            for name in names
            if name.startswith("motionmae_core/") and name.endswith(".py")
        }
    assert {"blender_manifest.toml", "__init__.py", "operators.py", "fill.py", "batch.py"} <= names
    assert {"motionmae_core/motion/engine.py", "motionmae_core/runtime/network.py"} <= names
    for name, source in core_sources.items():
        assert not re.search(r"^\s*(import|from)\s+(torch|bpy)\b", source, re.MULTILINE), name
    # the shipped model as exported weights, which the torch-free runtime reads; never a torch checkpoint
    weights = {f"motionmae_core/weights/{path.name}" for path in (REPO / "motionmae_core" / "weights").glob("*.npz")}
    assert weights and {name for name in names if name.startswith("motionmae_core/weights/")} == weights
    assert not [name for name in names if name.endswith(".pt")]
    # the wheels the manifest lists (threadpoolctl, for the runtime's threads), as the package index has them
    wheels = tomllib.loads((REPO / "blender_manifest.toml").read_text())["wheels"]
    assert wheels and {wheel.removeprefix("./") for wheel in wheels} <= names


@pytest.mark.blender
def test_built_zip_passes_blenders_own_validation(bpy_module, tmp_path):
    archive = build_addon.build(tmp_path)
    validator = Path(bpy_module.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    result = subprocess.run(
        [sys.executable, str(validator), "validate", str(archive)], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0 and "Success" in result.stdout, result.stdout + result.stderr


def install_and_run(tmp_path, script, *arguments):
    """Installs the built zip into a fresh Blender user configuration and runs ``script`` there;
    returns the user folder and the JSON the script printed last."""
    archive = build_addon.build(tmp_path / "dist")
    user_resources = tmp_path / "blender-user"
    result = subprocess.run(
        [sys.executable, "-c", script, str(archive), *map(str, arguments)],
        env={**os.environ, "BLENDER_USER_RESOURCES": str(user_resources)},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return user_resources, json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.blender
def test_built_zip_installs_and_its_operators_run(bpy_module, tmp_path):
    """Interpolation on a one-bone armature, and the installed copy's own shipped model, without torch."""
    user_resources, report = install_and_run(tmp_path, INSTALL_AND_RUN)
    assert report["installed"] == report["filled"] == report["predicted"] == ["FINISHED"]
    assert Path(report["module"]).is_relative_to(user_resources)  # the installed copy ran, not the repository's
    assert report["frames"] == [float(frame) for frame in range(1, 17)]
    assert abs(report["halfway"] - 0.5) < 1e-6
    assert Path(report["weights"]).is_relative_to(user_resources) and report["weights"].endswith(".npz")
    assert report["window"] > 0
    assert report["torch"] is False
    # Blender installed the bundled wheel where it puts extensions' wheels
    assert list(user_resources.glob("extensions/.local/lib/python3*/site-packages/threadpoolctl.py"))


@pytest.mark.blender
@pytest.mark.real_data
def test_installed_zip_fills_mocap_with_the_shipped_model(bpy_module, bandai_dir, tmp_path):
    clip = bandai_dir / "dataset-2_walk_normal_005.bvh"
    if not clip.is_file():
        pytest.skip(f"{clip} is missing")
    _, report = install_and_run(tmp_path, INSTALL_AND_FILL_MOCAP, clip)
    assert report["method"] == "MODEL" and report["filled"] == ["FINISHED"]
    assert report["frames"] == [float(frame) for frame in range(1, 102)]
    assert report["torch"] is False
