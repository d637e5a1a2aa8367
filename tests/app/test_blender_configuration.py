"""A command-line job's throwaway Blender configuration goes with the process that made it."""

import os
import subprocess
import sys
from pathlib import Path

SCRIPT = """
import os
from motionmae_core.app.blender import use_a_throwaway_blender_configuration
use_a_throwaway_blender_configuration()
folder = os.environ["BLENDER_USER_RESOURCES"]
os.makedirs(os.path.join(folder, "extensions", ".cache"))  # as Blender fills it
print(folder, os.path.isdir(folder))
"""


def run_job(env: dict) -> list[str]:
    result = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    return result.stdout.split()


def test_a_jobs_throwaway_blender_configuration_is_removed_when_it_ends():
    env = {name: value for name, value in os.environ.items() if name != "BLENDER_USER_RESOURCES"}
    folder, existed = run_job(env)
    assert existed == "True"
    assert not Path(folder).exists()


def test_a_configuration_the_caller_names_is_used_and_kept(tmp_path):
    named = tmp_path / "blender-user"
    named.mkdir()
    folder, _ = run_job({**os.environ, "BLENDER_USER_RESOURCES": str(named)})
    assert Path(folder) == named
    assert (named / "extensions" / ".cache").is_dir()
