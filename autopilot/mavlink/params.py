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
list (PX4 restarts its list), and all transfers together send at most ``LIST_BURST``
values per tick and ``LIST_RATE_HZ`` per wall second (PX4 paces its list by the link's
bandwidth, not by the simulation), so that any number of requests costs the same.

A change is written to disk (``save``) before its echo goes out, so an acknowledged value
survives a kill; changes that come faster than ``SAVE_INTERVAL_S`` apart are written
together, their echoes held until then, so that a flood of PARAM_SETs costs a few writes
a second instead of one each; ``MAX_HELD_ECHOES`` held echoes are written at once, so that
a burst of sets (a parameter file of PX4's whole set) never releases more echoes at a time
than a link busy with telemetry queues.
"""

from __future__ import annotations

import math
import struct
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.rate_budget import RateBudget
from autopilot.params.registry import ParamError, ParamRegistry, ParamType


def encode_value(value: float | int, ptype: ParamType) -> float:
    """The float that goes into PARAM_VALUE.param_value."""
    if ptype is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(msg, ptype: ParamType) -> float | int:
    """The value a PARAM_SET carries for a parameter of type ``ptype``: an INT32 from the
    four bytes of its value field as sent (read through a Python float, a signalling-NaN
    bit pattern would come back changed)."""
    if ptype is not ParamType.INT32:
        return float(msg.param_value)
    frame = bytes(msg.get_msgbuf())
    header = 10 if frame[0] == mavlink.PROTOCOL_MARKER_V2 else 6
    length = frame[1]  # MAVLink 2 drops trailing zero bytes of the payload
    raw = frame[header : header + min(length, 4)].ljust(4, b"\0")
    return struct.unpack("<i", raw)[0]


class _BytewiseParamValue(mavlink.MAVLink_param_value_message):
    """PARAM_VALUE with an INT32's four bytes in its value field exactly (pymavlink would
    pack them through a float)."""

    def __init__(self, value: int, *fields) -> None:
        super().__init__(fields[0], encode_value(value, ParamType.INT32), *fields[1:])
        self.int_value = int(value)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack(
            "<iHH16sB", self.int_value, self.param_count, self.param_index,
            self._param_id_raw, self.param_type,
        )  # fmt: skip
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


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
    #: PARAM_VALUEs of lists sent per wall second at most (all transfers together).
    LIST_RATE_HZ = 2000.0
    #: Shortest wall time between two writes of the parameters, s.
    SAVE_INTERVAL_S = 0.1
    #: Held echoes that are written and sent without waiting for ``SAVE_INTERVAL_S``.
    MAX_HELD_ECHOES = 64

    def __init__(
        self, registry: ParamRegistry, on_change=None, say=None, save=None, clock=time.monotonic
    ) -> None:
        #: The wall clock (monotonic s).
        self.clock = clock
        self.registry = registry
        self.names = list(registry)
        self.on_change = on_change or (lambda name: None)
        self.say = say or (lambda severity, text: None)
        self.save = save or (lambda: None)
        #: Echoes of changes not yet written, by parameter name.
        self._unsaved: dict[str, Callable[[str], None]] = {}
        self._saved_at = -math.inf
        self._list_budget = RateBudget(self.LIST_RATE_HZ, float(self.LIST_BURST), self.clock)
        #: requester -> [reply function, next index] of each list transfer in progress.
        self._lists: OrderedDict[Hashable, list] = OrderedDict()

    def value_message(self, mav: mavlink.MAVLink, name: str) -> mavlink.MAVLink_message:
        d = self.registry.definition(name)
        index = self.registry.index(name)  # a dict look-up: lists run to 1700 values
        if d.type is ParamType.INT32:
            return _BytewiseParamValue(
                self.registry[name], name.encode("ascii"), d.type.value, len(self.names), index
            )
        return mav.param_value_encode(
            name.encode("ascii"),
            encode_value(self.registry[name], d.type),
            d.type.value,
            len(self.names),
            index,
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
            value = decode_value(msg, d.type)
            try:
                if d.type is ParamType.REAL32 and not math.isfinite(value):
                    raise ParamError(f"{name}: not a finite number")
                old = self.registry[name]
                self.registry.set(name, value)
                if self.registry[name] != old:
                    self.on_change(name)
                    self._unsaved[name] = broadcast
                    self._save_due()
                    return
            except ParamError as exc:
                self.say(4, f"Parameter not set: {exc}"[:50])
        if name in self._unsaved:
            return  # its echo follows the write
        broadcast(name)

    def _save_due(self) -> None:
        """Write the unsaved changes and send their echoes, unless the last write was less
        than ``SAVE_INTERVAL_S`` ago and fewer than ``MAX_HELD_ECHOES`` are held (then
        ``tick`` or a later change does it)."""
        now = self.clock()
        if not self._unsaved:
            return
        if now - self._saved_at < self.SAVE_INTERVAL_S and len(self._unsaved) < (
            self.MAX_HELD_ECHOES
        ):
            return
        self._saved_at = now
        self.save()
        unsaved, self._unsaved = self._unsaved, {}
        for name, broadcast in unsaved.items():
            broadcast(name)

    def tick(self) -> None:
        """Write changes held back, then send the next values of the list transfers in
        progress, in turn (see module docstring)."""
        self._save_due()
        lists = self._lists
        if not lists:
            return
        budget = int(self._list_budget.refill())
        self._list_budget.spend(budget)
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
