"""The vehicle's own software version: the installed package and the git commit of its source.

Looked up once, when first asked (``VehicleServices.software``): the package version from
its metadata, the commit, branch and commit time from ``git`` when the source is a git
checkout (nothing is asked of git otherwise, and a failing git leaves them empty).
"""

from __future__ import annotations

import functools
import subprocess
import time
from importlib import metadata
from pathlib import Path

from autopilot.services.vehicle_link import SoftwareVersion

PACKAGE = "pida-sitl"
#: The folder the source lives in (a git checkout's work tree, when it is one).
SOURCE_ROOT = Path(__file__).resolve().parents[2]
#: Longest a git query may take (s).
GIT_TIMEOUT_S = 2.0


def _git(*args: str) -> str:
    try:
        done = subprocess.run(
            ["git", "-C", str(SOURCE_ROOT), *args],
            capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout.strip()


@functools.cache
def software_version() -> SoftwareVersion:
    """This process's software (see module docstring)."""
    try:
        version = metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        version = ""
    if not (SOURCE_ROOT / ".git").exists():
        return SoftwareVersion(PACKAGE, version)
    git_hash = _git("rev-parse", "HEAD")
    if len(git_hash) != 40:
        return SoftwareVersion(PACKAGE, version)
    branch = _git("rev-parse", "--abbrev-ref", "HEAD")
    stamp = _git("log", "-1", "--format=%ct")
    commit_time = ""
    if stamp.isdigit():
        commit_time = time.strftime("%b %d %Y %H:%M:%S", time.gmtime(int(stamp)))
    return SoftwareVersion(PACKAGE, version, git_hash, "" if branch == "HEAD" else branch,
                           commit_time)  # fmt: skip
