"""A vehicle's parameters kept on disk between runs, as PX4 SITL keeps them per instance.

The file holds only the values that differ from the vehicle's defaults (registry defaults
plus the airframe file), as ``NAME VALUE`` lines that MAVProxy's ``param load`` and this
project's loader read; QGC's five-column files are read too. It is rewritten atomically
(temporary file, fsync, rename) after every change, so a process killed at any moment
leaves either the previous file or the new one, never a torn one.

Without ``--params``, ``pida-sitl`` keeps instance N's file at
``$XDG_STATE_HOME/pida-sitl/instance-N/parameters.params`` (``~/.local/state`` when
``XDG_STATE_HOME`` is unset); ``PIDA_SITL_STATE_DIR`` replaces the ``.../pida-sitl`` part.
"""

from __future__ import annotations

import os
from pathlib import Path

from autopilot.params.registry import ParamRegistry
from common.param_file import format_value, write_text_atomic

#: Set from the instance number at every start, never stored.
DERIVED = frozenset({"MAV_SYS_ID"})


def default_param_file(instance: int) -> Path:
    """Where instance ``instance`` keeps its parameters when no file is named."""
    root = os.environ.get("PIDA_SITL_STATE_DIR")
    if root is None:
        state = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
        root = Path(state) / "pida-sitl"
    return Path(root) / f"instance-{instance}" / "parameters.params"


class ParamFile:
    """Saves the changed parameters of ``params`` to ``path`` (see module docstring).

    ``defaults`` are the values against which "changed" is judged (taken from ``params``
    when not given, so create it before applying the file).
    """

    def __init__(
        self, params: ParamRegistry, path: Path, defaults: dict[str, float | int] | None = None
    ) -> None:
        self.params = params
        self.path = Path(path)
        self.defaults = dict(params.values() if defaults is None else defaults)

    def load(self) -> bool:
        """Apply the file if it exists (all or nothing, ``ParamError`` if invalid)."""
        if not self.path.exists():
            return False
        self.params.load(self.path)
        return True

    def changed(self) -> dict[str, float | int]:
        """Parameters whose value differs from the defaults, in registry order."""
        return {
            name: value
            for name, value in self.params.values().items()
            if name not in DERIVED and value != self.defaults.get(name)
        }

    def save(self) -> None:
        """Write the changed values atomically (an empty list when none changed)."""
        lines = [
            "# pida-sitl parameters: values that differ from the vehicle's defaults",
            *(f"{name} {format_value(value)}" for name, value in self.changed().items()),
        ]
        write_text_atomic(self.path, "\n".join(lines) + "\n")
