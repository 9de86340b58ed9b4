"""The instance's folder, laid out as PX4 SITL's ``rootfs/N``.

PX4 SITL runs each instance in its own working directory: the parameters, the dataman
(plans), ``log/YYYY-MM-DD/HH_MM_SS.ulg`` (the logger's flight logs) and whatever a client
writes over MAVLink FTP, whose root it is. ``InstanceRoot`` is that folder here: named by
``pida-sitl --root``, else the parameter file's folder, else (``--ephemeral-params``) a
temporary folder removed when the vehicle stops.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

#: The logger's folder inside the root (PX4: ``PX4_STORAGEDIR "/log"``).
LOG_FOLDER = "log"


class InstanceRoot:
    """The folder of one instance (see module docstring); ``path`` None makes a temporary
    one for instance ``instance``."""

    def __init__(self, path: Path | None = None, instance: int = 0) -> None:
        self.temporary = path is None
        if path is None:
            path = Path(tempfile.mkdtemp(prefix=f"pida-sitl-{instance}-"))
        self.path = Path(path).resolve()
        self.path.mkdir(parents=True, exist_ok=True)

    @property
    def log_dir(self) -> Path:
        """Where flight logs go (created when the first is written)."""
        return self.path / LOG_FOLDER

    def close(self) -> None:
        """Remove the folder if it is temporary."""
        if self.temporary:
            shutil.rmtree(self.path, ignore_errors=True)
