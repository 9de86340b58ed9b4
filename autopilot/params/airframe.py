"""The airframe file and the named parameter files shipped with the vehicle.

``pida_quad.params`` is applied over the registry's defaults when a vehicle starts, as PX4
applies its airframe file for ``SYS_AUTOSTART``: its PIDA gains and derivative form are
the output of the ``pida-tune`` command its header names. ``NAMED_FILES`` are parameter
files a user loads by name instead of by path (``--params hand-design``).
"""

from __future__ import annotations

from pathlib import Path

from autopilot.params.definitions import default_registry
from autopilot.params.registry import ParamRegistry

AIRFRAMES = Path(__file__).with_name("airframes")
AIRFRAME_FILE = AIRFRAMES / "pida_quad.params"
#: Parameter files shipped by name: the hand-designed gains the tuner starts from.
NAMED_FILES = {"hand-design": AIRFRAMES / "pida_quad_hand.params"}


def resolve_param_file(name_or_path: str | Path) -> Path:
    """The file of a shipped name (``NAMED_FILES``), else ``name_or_path`` as a path."""
    return NAMED_FILES.get(str(name_or_path), Path(name_or_path))


def vehicle_registry(params_file: str | Path | None = None) -> ParamRegistry:
    """Registry defaults, then the airframe file, then ``params_file`` if given (a path
    or a name of ``NAMED_FILES``).

    Raises ``ParamError`` (with a one-line reason) for an unreadable or invalid file.
    """
    params = default_registry()
    params.load(AIRFRAME_FILE)
    if params_file is not None:
        params.load(resolve_param_file(params_file))
    return params
