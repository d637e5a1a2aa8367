"""Shared fixtures: the real motion data (through ../shared/data/unpack.sh) and bpy."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from motionmae_core.app.blender import use_a_throwaway_blender_configuration

REPO = Path(__file__).resolve().parents[1]
UNPACK_SCRIPT = REPO.parent / "shared" / "data" / "unpack.sh"


@pytest.fixture(autouse=True, scope="session")
def torch_on_one_thread():
    """Tests run torch on one thread: tiny models gain nothing from two, and on a busy
    CPU two threads can wait on each other for long."""
    try:
        import torch
    except ImportError:  # the Blender-only environments
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def data_cache() -> Path:
    if not UNPACK_SCRIPT.exists():
        pytest.skip(f"shared motion data absent: {UNPACK_SCRIPT} not found")
    result = subprocess.run(["bash", str(UNPACK_SCRIPT)], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        pytest.skip(f"shared motion data could not be unpacked: {result.stderr.strip()}")
    return Path(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def bandai_dir(data_cache) -> Path:
    path = data_cache / "bandai-namco" / "Bandai-Namco-Research-Motiondataset-2" / "data"
    if not path.is_dir():
        pytest.skip(f"Bandai-Namco-2 data absent at {path}")
    return path


@pytest.fixture(scope="session")
def bandai1_dir(data_cache) -> Path:
    path = data_cache / "bandai-namco" / "Bandai-Namco-Research-Motiondataset-1" / "data"
    if not path.is_dir():
        pytest.skip(f"Bandai-Namco-1 data absent at {path}")
    return path


@pytest.fixture(scope="session")
def h36m_dir(data_cache) -> Path:
    path = data_cache / "h3.6m" / "dataset"
    if not path.is_dir():
        pytest.skip(f"Human3.6M data absent at {path}")
    return path


@pytest.fixture(scope="session")
def bpy_module():
    """Real Blender as a module, with a throwaway user configuration."""
    use_a_throwaway_blender_configuration()
    bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")
    return bpy


@pytest.fixture
def empty_blend(bpy_module):
    bpy_module.ops.wm.read_factory_settings(use_empty=True)
    return bpy_module
