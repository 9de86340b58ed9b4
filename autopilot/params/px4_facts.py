"""PX4's multicopter parameter set, from the fact table ``px4_facts.json``.

The table lists every parameter of PX4's SITL build (``px4_sitl_default``) that a
multicopter has, with PX4's type, range, unit, group, value and bit labels and the SITL
``gz_x500`` quadcopter's default; its header names the PX4 release it was read from
(``px4_facts_build`` rebuilds it). The vehicle defines its own parameters in
``definitions``; the table supplies the rest as ``acts_here=False`` definitions, so that a
ground station or script finds, reads and sets any PX4 parameter (within PX4's range) at
once instead of waiting for a timeout, while the vehicle flies as before.

Where PX4 gives no range the type's full range applies (PX4 itself checks none); a
boolean (``"boolean": true`` in the table) takes 0 or 1, labelled Disabled and Enabled as
PX4's parameter metadata labels them.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from autopilot.params.registry import ParamDef, ParamType

__all__ = [
    "FACTS_FILE",
    "conflicts",
    "facts",
    "inactive_definitions",
    "px4_source",
    "with_px4_group",
]

FACTS_FILE = Path(__file__).with_name("px4_facts.json")
#: Suffix of the description of a parameter that exists here only for clients.
NO_EFFECT = " (PX4 parameter; no effect on this vehicle)"

_TYPES = {"INT32": ParamType.INT32, "FLOAT": ParamType.REAL32}
_INT32_RANGE = (-(2**31), 2**31 - 1)
_FLOAT_RANGE = (-3.4028234663852886e38, 3.4028234663852886e38)  # largest finite REAL32


@functools.cache
def _table() -> dict[str, Any]:
    return json.loads(FACTS_FILE.read_text(encoding="utf-8"))


def px4_source() -> dict[str, Any]:
    """Where the table comes from: PX4 ``version`` (release tag), ``commit``, ``target``,
    ``airframe`` and ``count``."""
    return dict(_table()["px4"])


@functools.cache
def facts() -> dict[str, dict[str, Any]]:
    """PX4's facts of each parameter, by name (``type`` INT32/FLOAT, ``default``, ``min``,
    ``max``, ``unit``, ``decimal``, ``group``, ``short``, ``values``, ``bitmask``,
    ``reboot_required``, ``boolean``, ``px4_default`` where the SITL quadcopter's start-up
    overrides PX4's compiled default, and ``source``, the PX4 folder that defines it).
    Treat as read-only."""
    return {f["name"]: f for f in _table()["parameters"]}


def _range(fact: dict[str, Any]) -> tuple[float, float]:
    lo, hi = _INT32_RANGE if fact["type"] == "INT32" else _FLOAT_RANGE
    return fact.get("min", lo), fact.get("max", hi)


def _definition(fact: dict[str, Any]) -> ParamDef:
    lo, hi = _range(fact)
    return ParamDef(
        fact["name"],
        fact["default"],
        lo,
        hi,
        fact["short"] + NO_EFFECT,
        fact.get("unit", ""),
        _TYPES[fact["type"]],
        group=fact.get("group", ""),
        values=tuple((v, label) for v, label in fact.get("values", ())),
        bitmask=tuple((b, label) for b, label in fact.get("bitmask", ())),
        acts_here=False,
        reboot_required=fact.get("reboot_required", False),
        decimal=fact.get("decimal"),
    )


@functools.cache
def _all_definitions() -> tuple[ParamDef, ...]:
    return tuple(_definition(f) for f in facts().values())


def inactive_definitions(defined: Iterable[str]) -> list[ParamDef]:
    """PX4's parameters other than ``defined`` (the vehicle's own), in name order, each
    ``acts_here=False`` with PX4's type, default, range and labels."""
    skip = set(defined)
    return [d for d in _all_definitions() if d.name not in skip]


def with_px4_group(d: ParamDef) -> ParamDef:
    """``d`` with PX4's group where it has a PX4 name and no group of its own."""
    fact = facts().get(d.name)
    if fact is None or d.group or not fact.get("group"):
        return d
    return dataclasses.replace(d, group=fact["group"])


def conflicts(definitions: Iterable[ParamDef]) -> list[str]:
    """How the vehicle's definitions of PX4-named parameters differ from PX4's: type,
    range (where PX4 gives one) and default, one line each. The vehicle's definition is
    the one in force; a type conflict breaks clients that check types (MAVSDK)."""
    out = []
    for d in definitions:
        fact = facts().get(d.name)
        if fact is None or not d.acts_here:
            continue
        px4_type = _TYPES[fact["type"]]
        if d.type is not px4_type:
            out.append(f"{d.name}: type {d.type.name}, PX4 {px4_type.name}")
        lo, hi = fact.get("min"), fact.get("max")
        if (lo is not None and d.min != lo) or (hi is not None and d.max != hi):
            px4 = f"[{'-' if lo is None else f'{lo:g}'}, {'-' if hi is None else f'{hi:g}'}]"
            out.append(f"{d.name}: range [{d.min:g}, {d.max:g}], PX4 {px4}")
        if d.default != fact["default"]:
            out.append(f"{d.name}: default {d.default:g}, PX4 SITL {fact['default']:g}")
    return out
