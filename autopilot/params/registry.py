"""A typed parameter registry with ranges, in the style of PX4's parameter system.

Names follow PX4 where PX4 has the same parameter (``MPC_XY_VEL_MAX`` ...) and carry the
``PIDA_`` prefix for the paper's controller. Names are at most 16 characters, as MAVLink's
PARAM_VALUE allows. Values are held as Python floats or ints; the type decides how they go on
the wire (MAV_PARAM_TYPE_REAL32 or INT32).

Parameter files are text, one ``NAME VALUE`` per line with ``#`` comments (the format
MAVProxy's ``param load`` reads); the reader also accepts QGroundControl's tab-separated
``sysid compid NAME VALUE type`` lines.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from common.param_file import ParamError, format_value, read_param_file, write_text_atomic

__all__ = ["ParamDef", "ParamError", "ParamRegistry", "ParamType", "read_param_file"]


class ParamType(Enum):
    """Wire types, with their MAV_PARAM_TYPE numbers."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name, default, inclusive range, type, unit and meaning.

    ``group`` is its page in a ground station (PX4's parameter group); ``values`` the
    labels of an enumeration and ``bitmask`` those of its bits, as (value or bit, label);
    ``acts_here`` False marks a PX4 parameter that exists so that clients find it but has
    no effect on this vehicle; ``reboot_required`` that a change acts after a restart;
    ``decimal`` the decimal places a ground station shows (None: its own choice).
    """

    name: str
    default: float
    min: float
    max: float
    description: str
    unit: str = ""
    type: ParamType = ParamType.REAL32
    group: str = ""
    values: tuple[tuple[int, str], ...] = ()
    bitmask: tuple[tuple[int, str], ...] = ()
    acts_here: bool = True
    reboot_required: bool = False
    decimal: int | None = None

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name longer than 16 characters: {self.name}")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"default of {self.name} outside its range")


def _real32(x: float) -> float:
    """``x`` rounded to the nearest REAL32, the value a PARAM_VALUE carries."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _within_real32(v: float, d: ParamDef) -> bool:
    """Whether ``v`` is within ``d``'s range as REAL32s: a client that read a bound (say
    0.1, carried as 0.100000001) may write it back."""
    return _real32(d.min) <= _real32(v) <= _real32(d.max)


class ParamRegistry:
    """Current values of a fixed set of parameter definitions, in definition order.

    Look-ups by name and by position are dict look-ups: the vehicle has PX4's thousand and
    more parameters, and a ground station reads them one message at a time.
    """

    def __init__(self, definitions: Iterable[ParamDef]) -> None:
        self._defs: dict[str, ParamDef] = {}
        for d in definitions:
            if d.name in self._defs:
                raise ValueError(f"parameter defined twice: {d.name}")
            self._defs[d.name] = d
        self._index = {n: i for i, n in enumerate(self._defs)}
        self._values: dict[str, float | int] = {
            n: self._cast(d, d.default) for n, d in self._defs.items()
        }

    @staticmethod
    def _cast(d: ParamDef, value: float) -> float | int:
        return int(value) if d.type is ParamType.INT32 else float(value)

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __iter__(self) -> Iterator[str]:
        return iter(self._defs)

    def __len__(self) -> int:
        return len(self._defs)

    def __getitem__(self, name: str) -> float | int:
        return self._values[self._definition(name).name]

    def definition(self, name: str) -> ParamDef:
        """The definition of ``name``; ParamError if there is none."""
        return self._definition(name)

    def _definition(self, name: str) -> ParamDef:
        try:
            return self._defs[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def index(self, name: str) -> int:
        """Position of ``name`` in the full list (the PARAM_VALUE param_index)."""
        try:
            return self._index[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def set(self, name: str, value: float) -> float | int:
        """Set ``name`` to ``value`` after checking type and range; returns the stored value.

        A refused value leaves the current one in place.
        """
        self._values[name] = self._checked(name, value)
        return self._values[name]

    def _checked(self, name: str, value: float) -> float | int:
        """``value`` as ``name`` stores it; ParamError if its type or range refuse it."""
        d = self._definition(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: not a number: {value!r}") from None
        if not math.isfinite(v):
            raise ParamError(f"{name}: value must be finite, got {value!r}")
        if d.type is ParamType.INT32 and v != int(v):
            raise ParamError(f"{name} is an integer parameter, got {value!r}")
        if not d.min <= v <= d.max and not (d.type is ParamType.REAL32 and _within_real32(v, d)):
            raise ParamError(f"{name}={value!r} outside its range [{d.min:g}, {d.max:g}]")
        return self._cast(d, v)

    def update(self, values: dict[str, float]) -> None:
        """Set several parameters; all are checked before any is changed."""
        staged = {name: self._checked(name, value) for name, value in values.items()}
        self._values.update(staged)

    def values(self) -> dict[str, float | int]:
        """A copy of all current values."""
        return dict(self._values)

    def reset(self) -> None:
        """Every parameter back to its default."""
        self._values = {n: self._cast(d, d.default) for n, d in self._defs.items()}

    # -- parameter files -------------------------------------------------------------------

    def load(self, path: str | Path) -> None:
        """Apply a parameter file; nothing changes unless the whole file is valid."""
        self.update(read_param_file(path))

    def save(self, path: str | Path, names: Iterable[str] | None = None, header: str = "") -> None:
        """Write ``names`` (default: all) atomically as ``NAME VALUE`` lines."""
        selected = list(self._defs) if names is None else [self._definition(n).name for n in names]
        lines = [f"# {line}" for line in header.splitlines()]
        lines += [f"{n} {format_value(self._values[n])}" for n in selected]
        write_text_atomic(Path(path), "\n".join(lines) + "\n")
