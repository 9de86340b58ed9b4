"""The parameter metadata file in PX4's format (``parameters.json``, what PX4's build
generates from its parameter definitions and QGroundControl and MAVSDK's
``component_metadata`` read), generated from the registry's definitions.

The file: ``{"version": 1, "parameters": [...]}`` with one object per parameter, in the
registry's order, with PX4's keys (``px4params/jsonout.py``): ``name``, ``type``
(``Int32`` or ``Float``), ``default``, ``group`` (PX4's default ``Miscellaneous`` where a
parameter has none), ``category`` (``Standard``), ``shortDesc``, and where they apply
``min`` and ``max`` (left out where the range is the type's whole range, as PX4 leaves
out a range it does not declare), ``units``, ``decimalPlaces``, ``rebootRequired``,
``values`` (``{"value", "description"}``) and ``bitmask`` (``{"index", "description"}``,
the bit's index). A parameter with no effect on this vehicle says so in ``shortDesc``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from autopilot.params.registry import ParamDef, ParamRegistry, ParamType

__all__ = ["NO_EFFECT_NOTE", "parameter_entry", "parameters_json", "parameters_metadata"]

#: Appended to the description of a parameter that does not act here and does not say so.
NO_EFFECT_NOTE = " (no effect in this simulator)"
#: PX4's group of a parameter declared without one.
DEFAULT_GROUP = "Miscellaneous"

_TYPE_NAMES = {ParamType.INT32: "Int32", ParamType.REAL32: "Float"}
_INT32_RANGE = (-(2**31), 2**31 - 1)
_FLOAT_MAX = 3.4028234663852886e38  # largest finite REAL32


def _typed(d: ParamDef, value: float) -> int | float:
    return int(value) if d.type is ParamType.INT32 else float(value)


def _whole_range(d: ParamDef) -> tuple[float, float]:
    if d.type is ParamType.INT32:
        return _INT32_RANGE
    return -_FLOAT_MAX, _FLOAT_MAX


def _description(d: ParamDef) -> str:
    text = d.description.strip()
    if not d.acts_here and "no effect" not in text.lower():
        text += NO_EFFECT_NOTE
    return text


def parameter_entry(d: ParamDef) -> dict[str, Any]:
    """One parameter as PX4's ``parameters.json`` has it (see module docstring)."""
    entry: dict[str, Any] = {
        "name": d.name,
        "type": _TYPE_NAMES[d.type],
        "default": _typed(d, d.default),
        "group": d.group or DEFAULT_GROUP,
        "category": "Standard",
        "shortDesc": _description(d),
    }
    lo, hi = _whole_range(d)
    if d.min > lo:
        entry["min"] = _typed(d, d.min)
    if d.max < hi:
        entry["max"] = _typed(d, d.max)
    if d.unit:
        entry["units"] = d.unit
    if d.decimal is not None:
        entry["decimalPlaces"] = int(d.decimal)
    if d.reboot_required:
        entry["rebootRequired"] = True
    if d.values:
        entry["values"] = [{"value": _typed(d, v), "description": label} for v, label in d.values]
    if d.bitmask:
        entry["bitmask"] = [{"index": int(bit), "description": label} for bit, label in d.bitmask]
    return entry


def parameters_metadata(definitions: Iterable[ParamDef]) -> dict[str, Any]:
    """The whole file as a JSON object."""
    return {"version": 1, "parameters": [parameter_entry(d) for d in definitions]}


def parameters_json(registry: ParamRegistry | Iterable[ParamDef]) -> bytes:
    """The file's bytes (UTF-8, keys sorted as PX4 writes them) for the definitions of
    ``registry`` (or the definitions given), in their order."""
    if isinstance(registry, ParamRegistry):
        definitions: Iterable[ParamDef] = (registry.definition(n) for n in registry)
    else:
        definitions = registry
    text = json.dumps(parameters_metadata(definitions), sort_keys=True, allow_nan=False)
    return text.encode("utf-8")
