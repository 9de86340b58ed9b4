"""The MAVLink mission protocol (INT variant) over the vehicle's mission store.

Upload (vehicle receives): MISSION_COUNT -> MISSION_REQUEST_INT for seq 0, 1, ... one at a
time -> MISSION_ITEM_INT (or legacy MISSION_ITEM) each -> MISSION_ACK ACCEPTED after the
last. Each item is checked as it arrives and the plan as a whole after the last: an item
that a MISSION_ITEM_INT could not carry back (``mission_store.unsendable``: x, y beyond
int32 once a legacy item's degrees are degE7, infinite floats) or that the vehicle cannot
fly (``autopilot.services.mission_check``) ends the transfer with the MISSION_ACK result
PX4 gives (UNSUPPORTED, UNSUPPORTED_FRAME, INVALID_PARAMx ...) and a status text, and the
plan that was there is kept.

Timing as PX4's (wall clock): a request not answered within ``RETRY_S`` is sent again;
after ``PROTOCOL_TIMEOUT_S`` without a message from the client the transfer is abandoned
with MISSION_ACK ERROR and a status text (a partial upload never replaces a plan).
Repeated items (a client's retries) are ignored; a repeated MISSION_COUNT restarts the
requests from item 0; the client's MISSION_ACK ends the transfer. When the ACK of a
finished upload is lost and the client sends its last item again, the ACK is sent again
(within ``PROTOCOL_TIMEOUT_S``); any other item outside an upload is answered MISSION_ACK
ERROR, as PX4 does.

One upload at a time: its partner is the client's system and component id, its link and
its UDP address. While it runs, another partner's MISSION_COUNT is answered MISSION_ACK
ERROR (PX4's answer to a second partner), its items are dropped with a status text, its
download requests and MISSION_CLEAR_ALL are ignored with a status text, so that a plan
never mixes two uploads. The partner's own download request or MISSION_CLEAR_ALL ends its
upload first (it has given up on it).

Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_ITEM_INT for each
MISSION_REQUEST_INT (or legacy MISSION_REQUEST), every field as uploaded.
MISSION_CLEAR_ALL empties a plan; MISSION_SET_CURRENT is answered by MISSION_CURRENT at
once. Plans of types 0 (mission), 1 (geofence) and 2 (rally) are stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.services.mission_check import (
    FRAME_MISSION,
    MissionResult,
    Rejection,
    check_item,
    check_plan,
)
from autopilot.services.mission_store import (
    INT32_MAX,
    INT32_MIN,
    MissionItem,
    MissionStore,
    unsendable,
)
from common.records import Severity, VehicleCommand

#: PX4's MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT: a request unanswered this long is sent
#: again (wall clock, s).
RETRY_S = 0.25
#: PX4's MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT: an upload whose client is silent this
#: long is abandoned; also how long a finished upload's ACK is repeated (wall clock, s).
PROTOCOL_TIMEOUT_S = 5.0
MAX_ITEMS = 1000
_NAMES = {0: "Mission", 1: "Geofence", 2: "Rally points"}


@dataclass
class _Partner:
    """The client of a transfer: its link, UDP address and (system, component) ids."""

    link: object
    addr: tuple
    src: tuple[int, int]

    def is_partner(self, link, addr, src) -> bool:
        return link is self.link and addr == self.addr and src == self.src


@dataclass
class _Upload(_Partner):
    mission_type: int
    count: int
    last_heard_s: float
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0


@dataclass
class _Finished(_Partner):
    """The last upload accepted: whom to ACK again if its last item comes again."""

    mission_type: int
    last_seq: int
    at_s: float


def _int32(value: float) -> int | None:
    whole = round(value) if math.isfinite(value) else None
    return whole if whole is not None and INT32_MIN <= whole <= INT32_MAX else None


def decode_item(msg, kind: str, mission_type: int) -> MissionItem | Rejection:
    """The stored form of a MISSION_ITEM_INT or legacy MISSION_ITEM (``kind``), or why a
    MISSION_ITEM_INT could not carry it back. A MISSION_ITEM carries x, y as plain numbers
    in MAV_FRAME_MISSION and as degrees (made degE7) in the other frames."""
    seq, x, y = int(msg.seq), msg.x, msg.y
    if kind == "MISSION_ITEM":
        scale = 1.0 if msg.frame == FRAME_MISSION else 1e7
        x, y = _int32(msg.x * scale), _int32(msg.y * scale)
        if x is None:
            reason = f"item {seq}: x {msg.x:g} out of range"
            return Rejection(MissionResult.INVALID_PARAM5_X, seq, reason)
        if y is None:
            reason = f"item {seq}: y {msg.y:g} out of range"
            return Rejection(MissionResult.INVALID_PARAM6_Y, seq, reason)
    item = MissionItem(
        seq, int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
        float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
        int(x), int(y), float(msg.z), mission_type,
    )  # fmt: skip
    return unsendable(item) or item


class MissionService:
    """The mission protocol of one vehicle over its ``store`` (``endpoint`` is the
    ``MavlinkEndpoint``: its outbox for status texts, its inbox for MISSION_SET_CURRENT)."""

    def __init__(self, endpoint, store: MissionStore) -> None:
        self.endpoint = endpoint
        self.store = store
        self._upload: _Upload | None = None
        self._finished: _Finished | None = None

    # -- helpers --------------------------------------------------------------------------

    @staticmethod
    def _type(msg) -> int:
        return int(getattr(msg, "mission_type", 0))

    def _ack(self, link, addr, src, result: int, mission_type: int) -> None:
        link.send(link.mav.mission_ack_encode(*src, result, mission_type), addr)

    def _request(self, up: _Upload) -> None:
        seq = len(up.items)
        up.link.send(up.link.mav.mission_request_int_encode(*up.src, seq, up.mission_type), up.addr)
        up.last_request_s = self._now()

    def _now(self) -> float:
        """Wall time (monotonic s) as the endpoint's timeline gives it."""
        return self.endpoint.timeline.now()

    def _say(self, severity: int, text: str) -> None:
        self.endpoint.outbox.say(severity, text)

    def _busy(self, link, addr, src, what: str) -> bool:
        """True (after saying so) if an upload of another partner runs: ``what`` is
        ignored. The partner's own ``what`` ends its upload (it has given up on it)."""
        up = self._upload
        if up is None:
            return False
        if up.is_partner(link, addr, src):
            self._upload = None
            return False
        self._say(Severity.WARNING, f"{what} ignored, an upload is in progress")
        return True

    # -- inbound --------------------------------------------------------------------------

    def handle(self, msg, addr, link) -> bool:
        """Handle ``msg`` if it belongs to the mission protocol; True if it did."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        store = self.store
        if kind == "MISSION_COUNT":
            self._count(msg, addr, link, src)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(msg, kind, addr, link, src)
        elif kind == "MISSION_ACK":
            up = self._upload
            if (
                up is not None
                and up.is_partner(link, addr, src)
                and self._type(msg) == up.mission_type
                and msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
            ):
                # The client cancelled. Any other ACK during an upload is a late one of an
                # earlier transfer (PX4 too ends an upload only on a cancel).
                self._upload = None
        elif kind == "MISSION_REQUEST_LIST":
            mtype = self._type(msg)
            if self._busy(link, addr, src, "Mission download request"):
                return True
            if mtype not in store.plans:
                self._ack(link, addr, src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            else:
                count = len(store.items(mtype))
                link.send(link.mav.mission_count_encode(*src, count, mtype), addr)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            up = self._upload
            if up is not None and not up.is_partner(link, addr, src):
                self._say(
                    Severity.WARNING, "Mission item request ignored, an upload is in progress"
                )
                return True
            items = store.items(self._type(msg))
            if 0 <= msg.seq < len(items):
                link.send(self._item_message(link, src, items[msg.seq]), addr)
            else:
                self._ack(link, addr, src, mavlink.MAV_MISSION_INVALID_SEQUENCE, self._type(msg))
        elif kind == "MISSION_CLEAR_ALL":
            mtype = self._type(msg)
            if self._busy(link, addr, src, "Mission clear"):
                return True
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
        if up is not None and not up.is_partner(link, addr, src):
            # PX4 answers a second partner ERROR and goes on with the first.
            self._ack(link, addr, src, mavlink.MAV_MISSION_ERROR, mtype)
            self._say(Severity.WARNING, "Upload refused, another upload is in progress")
            return
        self._upload = None
        self._finished = None
        if mtype not in store.plans:
            self._ack(link, addr, src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
        elif msg.count > MAX_ITEMS:
            self._ack(link, addr, src, mavlink.MAV_MISSION_NO_SPACE, mtype)
        elif msg.count == 0:
            self._commit(mtype, [])
            self._ack(link, addr, src, mavlink.MAV_MISSION_ACCEPTED, mtype)
        else:
            # A new transfer, or the client's repeat of its COUNT: ask from item 0 again.
            self._upload = _Upload(link, addr, src, mtype, int(msg.count), self._now())
            self._request(self._upload)

    def _item(self, msg, kind: str, addr, link, src) -> None:
        up = self._upload
        if up is None:
            self._stray_item(msg, addr, link, src)
            return
        if not up.is_partner(link, addr, src):
            self._say(Severity.CRITICAL, "Mission item refused, another upload is in progress")
            return
        up.last_heard_s = self._now()
        if self._type(msg) != up.mission_type or msg.seq != len(up.items):
            return  # a repeat (or one out of order): the retry timer asks again if needed
        decoded = decode_item(msg, kind, up.mission_type)
        rejection = (
            decoded if isinstance(decoded, Rejection) else check_item(decoded, up.mission_type)
        )
        if rejection is not None:
            self._reject(up, rejection)
            return
        up.items.append(decoded)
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
        self._finished = _Finished(
            up.link, up.addr, up.src, up.mission_type, up.count - 1, self._now()
        )

    def _stray_item(self, msg, addr, link, src) -> None:
        """An item with no upload running: the ACK again for a repeat of the last item of
        the upload just accepted (its ACK was lost), else ERROR, as PX4 answers."""
        mtype = self._type(msg)
        done = self._finished
        if (
            done is not None
            and done.is_partner(link, addr, src)
            and done.mission_type == mtype
            and msg.seq == done.last_seq
            and self._now() - done.at_s <= PROTOCOL_TIMEOUT_S
        ):
            self._ack(link, addr, src, mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        self._ack(link, addr, src, mavlink.MAV_MISSION_ERROR, mtype)
        self._say(Severity.WARNING, f"Mission item {msg.seq} ignored, no upload in progress")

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
        if up is None:
            return
        now = self._now()
        if now - up.last_heard_s > PROTOCOL_TIMEOUT_S:
            self._ack(up.link, up.addr, up.src, mavlink.MAV_MISSION_ERROR, up.mission_type)
            self._upload = None
            name = _NAMES.get(up.mission_type, "Plan")
            self._say(
                Severity.WARNING, f"{name} upload timed out at item {len(up.items)}, plan unchanged"
            )
        elif now - up.last_request_s >= RETRY_S:
            self._request(up)
