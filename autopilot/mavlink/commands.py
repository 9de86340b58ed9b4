"""COMMAND_LONG / COMMAND_INT (and SET_MODE): decode, answer or pass on, acknowledge.

Rules (spec section 3.1): every command addressed to this vehicle gets exactly one ACK per
copy received, targeted at its sender and sent to the address it came from, so a client's
retransmissions are each answered (every handler is idempotent: arming an armed vehicle or
re-entering the current mode is simply ACCEPTED). Unset parameters arrive as NaN and mean
"default". A command nobody knows is UNSUPPORTED.

The link's own requests (message intervals, message requests) are answered here at once,
the message asked for right after its ACK, to the requester only, as PX4 sends it. Every
other command becomes a
``common.records.VehicleCommand`` in the flight stack's inbox, as PX4's mavlink receiver
publishes ``vehicle_command`` for its commander; the flight stack answers at its next
navigation tick with a ``VehicleCommandAck``, which ``send_acks`` turns into COMMAND_ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from common.records import Result, VehicleCommand


def decode(msg, reply_to: object) -> VehicleCommand:
    """A COMMAND_LONG or COMMAND_INT as a ``VehicleCommand``: for COMMAND_INT, x/y degE7 are
    converted to degrees (kept as integers in MAV_FRAME_MISSION); for COMMAND_LONG,
    params 5-7 are lat, lon and alt as given."""
    p = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    command = int(msg.command)
    sender = (msg.get_srcSystem(), msg.get_srcComponent())
    if msg.get_type() == "COMMAND_INT":
        frame = int(msg.frame)
        x, y = int(msg.x), int(msg.y)
        lat = x * 1e-7 if frame != mavlink.MAV_FRAME_MISSION else float(x)
        lon = y * 1e-7 if frame != mavlink.MAV_FRAME_MISSION else float(y)
        return VehicleCommand(command, p, lat, lon, float(msg.z), frame, reply_to, command, sender)
    return VehicleCommand(
        command, p, float(msg.param5), float(msg.param6), float(msg.param7), None, reply_to,
        command, sender,
    )  # fmt: skip


def set_mode_command(msg, reply_to: object) -> VehicleCommand:
    """A SET_MODE message as the DO_SET_MODE it means, acknowledged as SET_MODE."""
    custom = int(msg.custom_mode)
    params = (float(msg.base_mode), float((custom >> 16) & 0xFF), float((custom >> 24) & 0xFF))
    return VehicleCommand(
        mavlink.MAV_CMD_DO_SET_MODE, (*params, math.nan), reply_to=reply_to,
        ack_as=mavlink.MAVLINK_MSG_ID_SET_MODE,
    )  # fmt: skip


#: A link request's answer: the MAV_RESULT and what to send after the ACK (None: nothing).
Answer = tuple[Result, Callable[[], None] | None]


class LinkRequests:
    """The commands about the link itself, answered at once (see module docstring).

    ``endpoint`` is the ``MavlinkEndpoint``: its stream tables and message builders.
    """

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        self.handlers: dict[int, Callable[[VehicleCommand, object], Answer]] = {
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_REQUEST_FLIGHT_INFORMATION: self._request_flight_information,
        }

    def answers(self, command: int) -> bool:
        return command in self.handlers

    def answer(self, cmd: VehicleCommand, link) -> Answer:
        return self.handlers[cmd.command](cmd, link)

    def _set_message_interval(self, cmd: VehicleCommand, link) -> Answer:
        msg_id, interval = cmd.params[0], cmd.params[1]
        if not math.isfinite(msg_id):
            return Result.DENIED, None
        gimbal = self.endpoint.gimbal_streams
        if gimbal.streams(int(msg_id)):
            if self.endpoint.topics.gimbal_status is None:
                return Result.UNSUPPORTED, None  # no gimbal
            ok = gimbal.set_interval(int(msg_id), interval)
            return (Result.ACCEPTED if ok else Result.DENIED), None
        ok = self.endpoint.streams[link.name].set_interval(int(msg_id), interval)
        if ok:
            self.endpoint.stream_intervals_changed()
        return (Result.ACCEPTED if ok else Result.UNSUPPORTED), None

    def _request_message(self, cmd: VehicleCommand, link) -> Answer:
        if not math.isfinite(cmd.params[0]):
            return Result.DENIED, None
        msg_id = int(cmd.params[0])
        ep = self.endpoint
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and ep.topics.home_position is None:
            return Result.TEMPORARILY_REJECTED, None
        if not ep.can_build(msg_id):
            return Result.UNSUPPORTED, None
        msg = ep.build(msg_id, link)
        if msg is None:
            # As PX4: a message with nothing to say now is DENIED (GPS_GLOBAL_ORIGIN before
            # the position estimate, ATTITUDE_TARGET on the ground).
            return Result.DENIED, None
        return Result.ACCEPTED, lambda: link.send(msg, _requester(cmd))

    def _request_flight_information(self, cmd: VehicleCommand, link) -> Answer:
        """The legacy request MAVSDK's ``info.get_flight_information()`` sends."""
        return self._legacy_request(cmd, link, mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION)

    def _request_capabilities(self, cmd: VehicleCommand, link) -> Answer:
        return self._legacy_request(cmd, link, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _legacy_request(self, cmd: VehicleCommand, link, msg_id: int) -> Answer:
        """A MAV_CMD_REQUEST_<message> command: param1 = 1 asks for the message, which
        follows the ACK; anything else is acknowledged with nothing sent."""
        if cmd.params[0] != 1.0:
            return Result.ACCEPTED, None
        ep = self.endpoint
        return Result.ACCEPTED, lambda: ep.send_message_id(msg_id, link, to=_requester(cmd))


def _requester(cmd: VehicleCommand):
    """The address a command came from (what its answer goes to)."""
    return cmd.reply_to[1]


__all__ = ["LinkRequests", "decode", "set_mode_command"]
