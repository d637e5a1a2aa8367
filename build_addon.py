"""Builds the installable Blender extension: dist/motionmae-<version>.zip.

The zip holds, at its root, the manifest and the add-on (blender_addon/),
plus a copy of motionmae_core's torch-free folders (motion/, runtime/ and
weights/) under motionmae_core/, which the add-on imports relative to its own package (blender_addon/core.py),
the shipped weights when there are any, and the wheels the manifest lists, as pip downloads them from the
package index (kept in build/wheels). Blender installs it with
Extensions > Install from Disk, or
``bpy.ops.extensions.package_install_files(filepath=..., repo="user_default")``.

    python build_addon.py [--output-dir dist]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent
MANIFEST = REPO / "blender_manifest.toml"
ADDON = REPO / "blender_addon"
CORE = REPO / "motionmae_core"
# what runs inside Blender, whole folders of it: numpy only, never torch
CORE_FOLDERS = ("motion", "runtime", "weights")
# bpy code of the benchmarks, not of the add-on
NOT_SHIPPED = ("bezier_baseline.py", "blender_jobs.py", "rig_benchmark.py")
WHEELS = REPO / "build" / "wheels"


def _shipped(path: Path) -> bool:
    # inside Blender only exported weights can run; torch checkpoints would only add megabytes
    return path.suffix in (".py", ".npz")


def _files(folder: Path):
    return sorted(path for path in folder.rglob("*") if path.is_file() and "__pycache__" not in path.parts)


def extension_files() -> dict[str, Path]:
    """Archive name -> source file, for everything the extension holds."""
    files = {"blender_manifest.toml": MANIFEST}
    files.update(
        {
            path.relative_to(ADDON).as_posix(): path
            for path in _files(ADDON)
            if path.suffix == ".py" and path.name not in NOT_SHIPPED
        }
    )
    files["motionmae_core/__init__.py"] = CORE / "__init__.py"
    for folder in CORE_FOLDERS:
        shipped = (path for path in _files(CORE / folder) if _shipped(path))
        files.update({f"motionmae_core/{path.relative_to(CORE).as_posix()}": path for path in shipped})
    return files


def wheel_files() -> dict[str, Path]:
    """Archive name -> wheel, for the wheels the manifest lists, each downloaded unmodified from the package
    index (as Blender requires) the first time; a wheel's file name says the project and version to fetch."""
    files = {}
    for listed in tomllib.loads(MANIFEST.read_text()).get("wheels", []):
        name = Path(listed).name
        path = WHEELS / name
        if not path.is_file():
            project, version = name.split("-")[:2]
            command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:"]
            subprocess.run([*command, "--dest", str(WHEELS), f"{project}=={version}"], check=True)
        if not path.is_file():
            raise FileNotFoundError(f"pip downloaded no {name} for the manifest's wheels")
        files[Path(listed).as_posix().removeprefix("./")] = path
    return files


def build(output_dir: Path) -> Path:
    version = tomllib.loads(MANIFEST.read_text())["version"]
    output_dir.mkdir(parents=True, exist_ok=True)
    archive = output_dir / f"motionmae-{version}.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zip_file:
        for name, path in {**extension_files(), **wheel_files()}.items():
            zip_file.write(path, name)
    return archive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=REPO / "dist")
    print(build(parser.parse_args().output_dir))


if __name__ == "__main__":
    main()
