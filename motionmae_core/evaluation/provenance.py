"""Where a reported number comes from: code commit and hardware."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path


@functools.cache
def git_commit() -> str:
    """The checkout's commit (with '+changes' when the tree differs from it outside docs/results/,
    where the tables being written go), or 'unknown'; as it was when this process first asked, which
    is when it imported this module."""
    repo = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"], cwd=repo, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs/results"],
            cwd=repo,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("+changes" if dirty else "")


def hardware() -> str:
    processor = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                processor = line.split(":", 1)[1].strip()
                break
    except OSError:
        processor = platform.processor()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{processor or platform.machine()}, {cores} cores, {platform.system()}"


def provenance_line() -> str:
    return f"commit {git_commit()}; hardware: {hardware()}"


# A table is written at the end of a run that may take an hour: it names the code the run imported, not a
# commit made while it ran.
git_commit()
