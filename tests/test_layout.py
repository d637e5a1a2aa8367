"""The package's boundaries, checked by walking every import (at the top of a module or inside a function):
the core never imports bpy or the add-on, and what ships in the extension never imports torch."""

import ast
from pathlib import Path

import pytest

import build_addon

CORE = Path(__file__).resolve().parents[1] / "motionmae_core"
SHIPPED_FOLDERS = ("motion", "runtime")
BLENDER = ("bpy", "addon_utils", "mathutils", "blender_addon")


def imported_modules(path: Path) -> set[str]:
    """The absolute name of every module ``path`` imports, relative imports resolved."""
    package = ["motionmae_core", *path.relative_to(CORE).parent.parts]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *(node.module.split(".") if node.module else [])])
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def core_files():
    return sorted(path for path in CORE.rglob("*.py") if "__pycache__" not in path.parts)


@pytest.mark.parametrize("path", core_files(), ids=lambda path: str(path.relative_to(CORE)))
def test_the_core_never_imports_blender(path):
    blender = {name for name in imported_modules(path) if name.split(".")[0] in BLENDER}
    assert not blender, f"{path.relative_to(CORE)} imports {sorted(blender)}"


@pytest.mark.parametrize("folder", SHIPPED_FOLDERS)
def test_the_shipped_folders_import_numpy_and_each_other_only(folder):
    """No torch, and nothing of the core outside the shipped folders (which would not be in the extension)."""
    for path in (CORE / folder).rglob("*.py"):
        for name in imported_modules(path):
            parts = name.split(".")
            assert parts[0] != "torch", f"{path.relative_to(CORE)} imports {name}"
            if parts[0] == "motionmae_core" and len(parts) > 1:
                assert parts[1] in SHIPPED_FOLDERS, f"{path.relative_to(CORE)} imports {name}, which is not shipped"


def test_the_extension_ships_the_folders_whole():
    shipped = set(build_addon.extension_files())
    for folder in SHIPPED_FOLDERS:
        for path in (CORE / folder).rglob("*.py"):
            assert f"motionmae_core/{path.relative_to(CORE).as_posix()}" in shipped
