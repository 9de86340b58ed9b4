"""Run ``pida-gcs`` as its own process against a test's vehicle, as a user's script does."""

from __future__ import annotations

import subprocess
import sys


def run_gcs(instance: int, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``pida-gcs --instance INSTANCE ARGS...``; a run past ``timeout`` (wall s) comes back
    as exit status -1 with the timeout in stderr, so the test's assertion names it."""
    cmd = [sys.executable, "-m", "groundstation.cli", "--instance", str(instance), *args]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return subprocess.CompletedProcess(exc.cmd, -1, exc.stdout or "", f"timeout: {exc}")
