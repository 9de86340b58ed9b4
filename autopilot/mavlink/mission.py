"""The MAVLink mission protocol (INT variant) over the vehicle's mission store.

Upload (vehicle receives): MISSION_COUNT -> MISSION_REQUEST_INT for seq 0, 1, ... one at a
time -> MISSION_ITEM_INT each -> MISSION_ACK ACCEPTED after the last. Each item is checked
as it arrives (``autopilot.services.mission_check``) and the plan as a whole after the
last: an item the vehicle cannot fly ends the transfer with the MISSION_ACK result PX4
gives (UNSUPPORTED, UNSUPPORTED_FRAME, INVALID_PARAMx ...) and a status text, and the plan
that was there is kept. A request not answered within ``RETRY_S`` (wall clock) is sent
again, up to ``RETRIES`` times, then the transfer is abandoned with MISSION_ACK ERROR (a
partial upload never replaces a plan). Repeated items (a client's retries) are ignored;
a repeated MISSION_COUNT before any item restarts the requests; the client's MISSION_ACK
(OPERATION_CANCELLED) ends the transfer; a second client starting an upload while one is
running is DENIED.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_ITEM_INT for each
MISSION_REQUEST_INT (or legacy MISSION_REQUEST), every field as uploaded.
MISSION_CLEAR_ALL empties a plan; MISSION_SET_CURRENT is answered by MISSION_CURRENT at
once. Plans of types 0 (mission), 1 (geofence) and 2 (rally) are stored.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.services.mission_check import Rejection, check_item, check_plan
from autopilot.services.mission_store import MissionItem, MissionStore
from common.records import VehicleCommand

RETRY_S = 0.5
RETRIES = 5
MAX_ITEMS = 1000
_NAMES = {0: "Mission", 1: "Geofence", 2: "Rally points"}


@dataclass
class _Upload:
    link: object
    addr: tuple
    src: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0


class MissionService:
    """The mission protocol of one vehicle over its ``store`` (``endpoint`` is the
    ``MavlinkEndpoint``: its outbox for status texts, its inbox for MISSION_SET_CURRENT)."""

    def __init__(self, endpoint, store: MissionStore) -> None:
        self.endpoint = endpoint
        self.store = store
        self._upload: _Upload | None = None

    # -- helpers --------------------------------------------------------------------------

    @staticmethod
    def _type(msg) -> int:
        return int(getattr(msg, "mission_type", 0))

    def _ack(self, link, addr, src, result: int, mission_type: int) -> None:
        link.send(link.mav.mission_ack_encode(*src, result, mission_type), addr)

    def _request(self, up: _Upload) -> None:
        seq = len(up.items)
        up.link.send(up.link.mav.mission_request_int_encode(*up.src, seq, up.mission_type), up.addr)
        up.last_request_s = time.monotonic()

    def _say(self, severity: int, text: str) -> None:
        self.endpoint.outbox.say(severity, text)

    # -- inbound --------------------------------------------------------------------------

    def handle(self, msg, addr, link) -> bool:
        """Handle ``msg`` if it belongs to the mission protocol; True if it did."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        store = self.store
        if kind == "MISSION_COUNT":
            self._count(msg, addr, link, src)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(msg, kind, src)
        elif kind == "MISSION_ACK":
            up = self._upload
            if up is not None and src == up.src:
                self._upload = None  # the client ended (or cancelled) the upload
        elif kind == "MISSION_REQUEST_LIST":
            mtype = self._type(msg)
            if mtype not in store.plans:
                self._ack(link, addr, src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            else:
                count = len(store.items(mtype))
                link.send(link.mav.mission_count_encode(*src, count, mtype), addr)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = store.items(self._type(msg))
            if 0 <= msg.seq < len(items):
                link.send(self._item_message(link, src, items[msg.seq]), addr)
            else:
                self._ack(link, addr, src, mavlink.MAV_MISSION_INVALID_SEQUENCE, self._type(msg))
        elif kind == "MISSION_CLEAR_ALL":
            mtype = self._type(msg)
            if mtype == mavlink.MAV_MISSION_TYPE_ALL:
                for t in store.plans:
                    self._commit(t, [])
            elif mtype in store.plans:
                self._commit(mtype, [])
            else:
                self._ack(link, addr, src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
                return True
            self._ack(link, addr, src, mavlink.MAV_MISSION_ACCEPTED, mtype)
        elif kind == "MISSION_SET_CURRENT":
            # The flight stack answers with MISSION_CURRENT (no COMMAND_ACK for a message).
            params = (float(msg.seq), 0.0, math.nan, math.nan)
            self.endpoint.inbox.submit(
                VehicleCommand(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, params)
            )
        else:
            return False
        return True

    def _count(self, msg, addr, link, src) -> None:
        mtype = self._type(msg)
        store = self.store
        up = self._upload
        if up is not None and src != up.src and not self._stale(up):
            self._ack(link, addr, src, mavlink.MAV_MISSION_DENIED, mtype)
            return
        if mtype not in store.plans:
            self._ack(link, addr, src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
        elif msg.count > MAX_ITEMS:
            self._ack(link, addr, src, mavlink.MAV_MISSION_NO_SPACE, mtype)
        elif msg.count == 0:
            self._upload = None
            self._commit(mtype, [])
            self._ack(link, addr, src, mavlink.MAV_MISSION_ACCEPTED, mtype)
        else:
            # A new transfer, or the client's repeat of its COUNT: ask from item 0 again.
            self._upload = _Upload(link, addr, src, mtype, int(msg.count))
            self._request(self._upload)

    @staticmethod
    def _stale(up: _Upload) -> bool:
        return time.monotonic() - up.last_request_s > RETRY_S * (RETRIES + 1)

    def _item(self, msg, kind: str, src) -> None:
        up = self._upload
        if up is None or src != up.src or self._type(msg) != up.mission_type:
            return
        if msg.seq != len(up.items):
            return  # a repeat (or one out of order): the retry timer asks again if needed
        x, y = msg.x, msg.y
        if kind == "MISSION_ITEM" and msg.frame != 2:  # float variant: degrees
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        item = MissionItem(
            int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
            int(msg.autocontinue), float(msg.param1), float(msg.param2),
            float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z),
            up.mission_type,
        )  # fmt: skip
        rejection = check_item(item, up.mission_type)
        if rejection is not None:
            self._reject(up, rejection)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up)
            return
        rejection = check_plan(up.items, up.mission_type)
        if rejection is not None:
            self._reject(up, rejection)
            return
        self._commit(up.mission_type, up.items)
        self._ack(up.link, up.addr, up.src, mavlink.MAV_MISSION_ACCEPTED, up.mission_type)
        self._upload = None

    def _reject(self, up: _Upload, rejection: Rejection) -> None:
        self._upload = None
        self._ack(up.link, up.addr, up.src, int(rejection.result), up.mission_type)
        name = _NAMES.get(up.mission_type, "Plan")
        self._say(3, f"{name} rejected, {rejection.reason}")

    def _commit(self, mission_type: int, items: list[MissionItem]) -> None:
        self.store.replace(mission_type, items)
        name = _NAMES.get(mission_type, "Plan")
        self._say(6, f"{name} with {len(items)} items received")

    @staticmethod
    def _item_message(link, src, item: MissionItem):
        return link.mav.mission_item_int_encode(
            *src, item.seq, item.frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
            item.mission_type,
        )  # fmt: skip

    # -- timers ---------------------------------------------------------------------------

    def tick(self) -> None:
        up = self._upload
        if up is None or time.monotonic() - up.last_request_s < RETRY_S:
            return
        if up.retries >= RETRIES:
            self._ack(up.link, up.addr, up.src, mavlink.MAV_MISSION_ERROR, up.mission_type)
            self._upload = None
            name = _NAMES.get(up.mission_type, "Plan")
            self._say(4, f"{name} upload timed out at item {len(up.items)}, plan unchanged")
            return
        up.retries += 1
        self._request(up)
