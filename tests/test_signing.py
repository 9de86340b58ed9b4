"""MAVLink 2 signing as PX4 does it: provision, sign, refuse, replay, disable, persist."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.signing_key import now_timestamp
from groundstation.mavlink_client import MavlinkClient
from groundstation.sitl import instance_ports

pytestmark = pytest.mark.slow

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


class _Null:
    def write(self, _data: bytes) -> None:
        pass


class RawPeer:
    """A bare UDP peer of a vehicle's GCS link: frames encoded (and signed, with a key)
    here, sent as raw bytes so that one can be sent twice."""

    def __init__(self, instance: int, key: bytes | None = None) -> None:
        self.vehicle = ("127.0.0.1", instance_ports(instance)[1])
        self.sysid = instance + 1
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(_Null(), srcSystem=245, srcComponent=190)
        self.parser = mavlink.MAVLink(_Null())
        self.parser.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = now_timestamp()

    def close(self) -> None:
        self.sock.close()

    def frame(self, msg) -> bytes:
        return msg.pack(self.mav)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle)

    def request_version(self) -> bytes:
        """A REQUEST_MESSAGE(AUTOPILOT_VERSION) frame, sent; its bytes returned."""
        data = self.frame(
            self.mav.command_long_encode(
                self.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip
        self.send(data)
        return data

    def acks(self, timeout_s: float = 1.0) -> list:
        """The REQUEST_MESSAGE acks that arrive within ``timeout_s`` (wall s), up to the
        first one accepted."""
        got = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                    got.append(m)
                    if m.result == mavlink.MAV_RESULT_ACCEPTED:
                        return got
        return got

    def answered(self, data: bytes | None = None) -> bool:
        """Whether the vehicle acknowledges ``data`` (default: a new version request)."""
        self.acks(0.1)  # drop what is in flight
        if data is None:
            self.request_version()
        else:
            self.send(data)
        return any(a.result == mavlink.MAV_RESULT_ACCEPTED for a in self.acks())

    def setup_signing(self, key: bytes, timestamp: int) -> None:
        self.send(self.frame(self.mav.setup_signing_encode(self.sysid, 1, key, timestamp)))
        time.sleep(0.3)


def _params(tmp_path) -> list[str]:
    return ["--params", str(tmp_path / "vehicle.params")]


def test_provision_sign_refuse_replay_disable_and_persist(sitl_factory, tmp_path):
    vehicle = sitl_factory(speed_factor=1.0, extra=_params(tmp_path))
    assert "signing off" in vehicle.ready_line
    plain = RawPeer(vehicle.instance)
    signed = RawPeer(vehicle.instance, KEY)
    forged = RawPeer(vehicle.instance, OTHER_KEY)
    try:
        assert plain.answered(), "an unsigned vehicle answers anyone"
        plain.setup_signing(KEY, now_timestamp())  # trust on first use

        assert not plain.answered(), "unsigned frames are refused once a key is set"
        assert not forged.answered(), "frames signed with another key are refused"
        frame = signed.request_version()
        assert any(a.result == mavlink.MAV_RESULT_ACCEPTED for a in signed.acks())
        assert not signed.answered(frame), "a replayed frame (same timestamp) is refused"
        assert signed.answered(), "a fresh signed frame is answered"

        # The vehicle signs what it sends: a client holding the key verifies it.
        client = MavlinkClient(
            f"udpout:127.0.0.1:{instance_ports(vehicle.instance)[1]}", vehicle.sysid,
            ids=(250, 190), signing_key=KEY,
        )  # fmt: skip
        try:
            assert client.heartbeat.get_signed()
        finally:
            client.conn.close()

        plain.setup_signing(OTHER_KEY, now_timestamp())
        assert signed.answered(), "an unsigned SETUP_SIGNING does not replace the key"
    finally:
        plain.close()
        forged.close()
    assert vehicle.stop() == 0

    # The key and the last timestamp survive a restart: frames from before it stay refused.
    vehicle = sitl_factory(speed_factor=1.0, extra=_params(tmp_path))
    assert "signing on" in vehicle.ready_line
    plain = RawPeer(vehicle.instance)
    fresh = RawPeer(vehicle.instance, KEY)
    try:
        assert not plain.answered()
        old = signed.frame(
            signed.mav.command_long_encode(
                vehicle.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip
        signed.mav.signing.timestamp -= 90 * 100_000  # stamped 90 s back: a recording
        stale = signed.frame(signed.mav.command_long_encode(
            vehicle.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
        ))  # fmt: skip
        assert not fresh.answered(stale), "a frame older than the stored timestamp is refused"
        assert fresh.answered(old) or fresh.answered(), "signed frames are answered after it"

        # A signed all-zero key disables signing: unsigned frames are answered again.
        fresh.send(fresh.frame(fresh.mav.setup_signing_encode(vehicle.sysid, 1, bytes(32), 0)))
        time.sleep(0.3)
        assert plain.answered()
    finally:
        plain.close()
        fresh.close()
        signed.close()
