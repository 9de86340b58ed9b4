"""The ground-station side of the MAVLink mission protocol (INT variant), as MAVSDK runs it:
each step waits ``STEP_S`` wall seconds and is retried up to ``RETRIES`` times.

``upload`` sends MISSION_COUNT (again until the first request) and answers each
MISSION_REQUEST_INT with its item; ``download`` sends MISSION_REQUEST_LIST, then requests
the items one by one; ``clear`` sends MISSION_CLEAR_ALL. A refusal raises
``TransferRefusedError`` with the vehicle's MISSION_ACK result and its reason (the status text
it sends); no answer raises ``TransferTimeoutError``.
"""

from __future__ import annotations

from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.plan import PlanItem

STEP_S = 0.5
RETRIES = 5

RESULT_NAMES = {
    mavlink.MAV_MISSION_ERROR: "error",
    mavlink.MAV_MISSION_UNSUPPORTED_FRAME: "unsupported frame",
    mavlink.MAV_MISSION_UNSUPPORTED: "unsupported command",
    mavlink.MAV_MISSION_NO_SPACE: "too many items",
    mavlink.MAV_MISSION_INVALID: "invalid item",
    **{mavlink.MAV_MISSION_INVALID_PARAM1 + i: f"invalid param{i + 1}" for i in range(7)},
    mavlink.MAV_MISSION_INVALID_SEQUENCE: "invalid sequence",
    mavlink.MAV_MISSION_DENIED: "denied",
    mavlink.MAV_MISSION_OPERATION_CANCELLED: "cancelled",
}
TYPE_NAMES = {0: "mission", 1: "geofence", 2: "rally points"}


class TransferError(Exception):
    pass


class TransferRefusedError(TransferError):
    def __init__(self, message: str, result: int) -> None:
        super().__init__(message)
        self.result = result


class TransferTimeoutError(TransferError):
    pass


def _refused(client: MavlinkClient, what: str, result: int) -> TransferRefusedError:
    text = client.recv("STATUSTEXT", 0.5)
    reason = f": {text.text}" if text is not None else ""
    name = RESULT_NAMES.get(result, f"result {result}")
    return TransferRefusedError(f"{what} refused ({name}){reason}", result)


def upload(client: MavlinkClient, items: list[PlanItem], mission_type: int) -> None:
    """Upload ``items`` as the plan of ``mission_type`` (0 mission, 1 fence, 2 rally)."""
    what = f"{TYPE_NAMES.get(mission_type, 'plan')} upload"
    mav = client.conn.mav
    mav.mission_count_send(client.target, 1, len(items), mission_type)
    requested = False
    silent = 0
    kinds = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
    while True:
        msg = client.recv(kinds, STEP_S, lambda m: getattr(m, "mission_type", 0) == mission_type)
        if msg is None:
            silent += 1
            if silent > RETRIES:
                raise TransferTimeoutError(f"{what}: no answer from the vehicle")
            if not requested:
                mav.mission_count_send(client.target, 1, len(items), mission_type)
            continue
        silent = 0
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise _refused(client, what, msg.type)
            return
        requested = True
        if 0 <= msg.seq < len(items):
            mav.send(_item_message(client, msg.seq, items[msg.seq], mission_type))


def _item_message(client: MavlinkClient, seq: int, item: PlanItem, mission_type: int):
    return mavlink.MAVLink_mission_item_int_message(
        client.target, 1, seq, item.frame, item.command, int(seq == 0), item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
        mission_type,
    )  # fmt: skip


def count(client: MavlinkClient, mission_type: int) -> int:
    """How many items the vehicle's plan of ``mission_type`` has."""
    for _ in range(RETRIES + 1):
        client.conn.mav.mission_request_list_send(client.target, 1, mission_type)
        msg = client.recv("MISSION_COUNT", STEP_S, lambda m: m.mission_type == mission_type)
        if msg is not None:
            return msg.count
    raise TransferTimeoutError("mission count: no answer from the vehicle")


def download(client: MavlinkClient, mission_type: int) -> list[PlanItem]:
    """The vehicle's plan of ``mission_type``."""
    what = f"{TYPE_NAMES.get(mission_type, 'plan')} download"
    mav = client.conn.mav

    def ask(send, kind, cond):
        for _ in range(RETRIES + 1):
            send()
            msg = client.recv([kind, "MISSION_ACK"], STEP_S, cond)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                raise _refused(client, what, msg.type)
            return msg
        raise TransferTimeoutError(f"{what}: no answer from the vehicle")

    def same_type(m) -> bool:
        return getattr(m, "mission_type", 0) == mission_type

    count = ask(
        lambda: mav.mission_request_list_send(client.target, 1, mission_type),
        "MISSION_COUNT",
        same_type,
    ).count
    items = []
    for seq in range(count):
        msg = ask(
            lambda s=seq: mav.mission_request_int_send(client.target, 1, s, mission_type),
            "MISSION_ITEM_INT",
            lambda m, s=seq: same_type(m) and getattr(m, "seq", s) == s,
        )
        items.append(
            PlanItem(
                msg.command, msg.frame, msg.param1, msg.param2, msg.param3, msg.param4,
                msg.x, msg.y, msg.z, msg.autocontinue,
            )
        )  # fmt: skip
    mav.mission_ack_send(client.target, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items


def clear(client: MavlinkClient, mission_type: int = mavlink.MAV_MISSION_TYPE_ALL) -> None:
    """Empty the plan of ``mission_type`` (all three by default)."""
    for _ in range(RETRIES + 1):
        client.conn.mav.mission_clear_all_send(client.target, 1, mission_type)
        ack = client.recv("MISSION_ACK", STEP_S, lambda m: m.mission_type == mission_type)
        if ack is None:
            continue
        if ack.type != mavlink.MAV_MISSION_ACCEPTED:
            raise _refused(client, "clear", ack.type)
        return
    raise TransferTimeoutError("clear: no answer from the vehicle")
