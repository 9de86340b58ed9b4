"""The MAVLink parameter protocol over the vehicle's ParamRegistry.

PX4 conventions, which MAVSDK and QGC rely on: types are INT32 or REAL32 only; INT32
values travel bytewise (the integer's four bytes placed in the float field, not a numeric
cast); every PARAM_SET is answered by a PARAM_VALUE carrying the value now in force and the
parameter's own type; PARAM_REQUEST_LIST streams every parameter with ``param_count`` and
its ``param_index``. A PARAM_SET that the registry refuses (wrong type, out of range, not a
number) leaves the value unchanged; the echo then shows the old value and a STATUSTEXT says
why. An unknown name (in a PARAM_SET, or a PARAM_REQUEST_READ by name or index) is
answered with PARAM_ERROR DOES_NOT_EXIST to its sender, as PX4 (v1.16 on) does.

One list transfer per requester: a repeated PARAM_REQUEST_LIST restarts that requester's
list (PX4 restarts its list), and all transfers together send ``LIST_BURST`` values per
tick, so that any number of requests costs the same.
"""

from __future__ import annotations

import math
import struct
from collections import OrderedDict
from collections.abc import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.params.registry import ParamError, ParamRegistry, ParamType


def encode_value(value: float | int, ptype: ParamType) -> float:
    """The float that goes into PARAM_VALUE.param_value."""
    if ptype is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, ptype: ParamType) -> float | int:
    """The value a PARAM_SET.param_value carries for a parameter of type ``ptype``."""
    if ptype is ParamType.INT32:
        return struct.unpack("<i", struct.pack("<f", wire))[0]
    return float(wire)


def param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


class ParamService:
    """Answers PARAM_REQUEST_LIST / _READ and PARAM_SET for one vehicle."""

    #: PARAM_VALUEs sent per tick while lists are streaming (all transfers together).
    LIST_BURST = 25
    #: List transfers kept at most (a new requester beyond it ends the oldest transfer).
    MAX_LISTS = 8

    def __init__(self, registry: ParamRegistry, on_change=None, say=None) -> None:
        self.registry = registry
        self.names = list(registry)
        self.on_change = on_change or (lambda name: None)
        self.say = say or (lambda severity, text: None)
        #: requester -> [reply function, next index] of each list transfer in progress.
        self._lists: OrderedDict[Hashable, list] = OrderedDict()

    def value_message(self, mav: mavlink.MAVLink, name: str) -> mavlink.MAVLink_message:
        d = self.registry.definition(name)
        return mav.param_value_encode(
            name.encode("ascii"),
            encode_value(self.registry[name], d.type),
            d.type.value,
            len(self.names),
            self.names.index(name),
        )

    def request_list(self, reply: Callable[[str], None], requester: Hashable) -> None:
        """Start (or restart) ``requester``'s list, sent through ``reply``."""
        lists = self._lists
        lists.pop(requester, None)
        if len(lists) >= self.MAX_LISTS:
            lists.popitem(last=False)
        lists[requester] = [reply, 0]

    def request_read(self, msg, reply, error=None) -> None:
        index = int(msg.param_index)
        name = param_name(msg.param_id)
        if index >= 0:
            if index < len(self.names):
                reply(self.names[index])
            elif error is not None:
                error(name, index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        if name in self.registry:
            reply(name)
        elif error is not None:
            error(name, index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def set(self, msg, broadcast, error=None) -> None:
        name = param_name(msg.param_id)
        if name not in self.registry:
            if error is not None:
                error(name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self.say(4, f"Parameter {name} unknown"[:50])
            return
        d = self.registry.definition(name)
        if int(msg.param_type) != d.type.value:
            self.say(4, f"Parameter {name}: type mismatch, not set")
        else:
            value = decode_value(msg.param_value, d.type)
            try:
                if d.type is ParamType.REAL32 and not math.isfinite(value):
                    raise ParamError(f"{name}: not a finite number")
                old = self.registry[name]
                self.registry.set(name, value)
                if self.registry[name] != old:
                    self.on_change(name)
            except ParamError as exc:
                self.say(4, f"Parameter not set: {exc}"[:50])
        broadcast(name)

    def tick(self) -> None:
        """Send the next ``LIST_BURST`` values of the transfers in progress, in turn."""
        lists = self._lists
        budget = self.LIST_BURST
        names = self.names
        while lists and budget > 0:
            requester, transfer = lists.popitem(last=False)
            reply, start = transfer
            share = max(budget // (len(lists) + 1), 1)
            end = min(start + share, len(names))
            for name in names[start:end]:
                reply(name)
            budget -= end - start
            if end < len(names):
                transfer[1] = end
                lists[requester] = transfer
