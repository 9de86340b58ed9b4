"""The vehicle's MAVLink side: its two UDP links, inbound dispatch, telemetry, status text.

Links (PX4 SITL, spec section 10), for instance N and system id N+1, component 1:

- API link: local port 14580+N, default remote 127.0.0.1:14540+N (MAVSDK, MAVROS);
- GCS link: local port 18570+N, default remote 127.0.0.1:14550 (QGC, MAVProxy).

``poll`` reads everything waiting and answers what the link answers itself (parameters,
pings, mission transfers, log downloads, message requests) at once; what is for the flight
stack (commands, setpoints, sticks, follow-me fixes, ground-station heartbeats) goes into its
inbox. ``tick`` sends what simulated time made due: the flight stack's command results,
status texts and mission progress from its outbox, the streams of its published records
(each message built once per tick for all links, and only for links someone receives:
``UdpLink.has_receiver``), parameter list bursts. Messages for component 100 go to the
camera's component (``autopilot.mavlink.camera_component``) when the vehicle has a
camera; messages addressed to another system or component are ignored; so are
undecodable datagrams. Nothing here reads the vehicle
itself: only the ``autopilot.services.vehicle_link.VehicleServices`` it is given.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import offboard, telemetry
from autopilot.mavlink.camera_component import CAMERA_COMPONENT_ID, CameraComponent
from autopilot.mavlink.commands import LinkRequests, decode, set_mode_command
from autopilot.mavlink.component_metadata import (
    MAVLINK_MSG_ID_COMPONENT_INFORMATION,
    MAVLINK_MSG_ID_COMPONENT_METADATA,
    component_metadata_for,
)
from autopilot.mavlink.console import Console
from autopilot.mavlink.ftp import FtpService
from autopilot.mavlink.gimbal_manager import BUILDERS as GIMBAL_BUILDERS
from autopilot.mavlink.gimbal_manager import GimbalStreams, setpoint_from
from autopilot.mavlink.link import Address, ReplayLink, UdpLink
from autopilot.mavlink.link_options import LinkOptions
from autopilot.mavlink.log_transfer import LogTransferService
from autopilot.mavlink.mission import MissionService
from autopilot.mavlink.params import ParamService
from autopilot.mavlink.shell import MavlinkShell
from autopilot.mavlink.signing import VehicleSigning
from autopilot.mavlink.timeline import (
    CLOSE,
    HEARTBEATS,
    POLL,
    TICK,
    MavlinkTimeline,
    ReplayTimeline,
)
from autopilot.services.vehicle_link import TopicSnapshot, VehicleServices, VehicleTopics
from common.records import FollowTarget, ManualControlSetpoint, VehicleCommand
from common.signing_key import read_key_file

API_LOCAL_PORT = 14580
API_REMOTE_PORT = 14540
GCS_LOCAL_PORT = 18570
GCS_REMOTE_PORT = 14550

#: Sent at once, in this order, when the vehicle's state changes.
_STATE_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_FENCE_STATUS,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
)

#: The signing key and last timestamp, in the vehicle's state folder (PX4: mavlink/).
SIGNING_STATE_FILE = "mavlink-signing-key.bin"

#: STATUSTEXT carries at most 50 characters per chunk.
STATUSTEXT_CHUNK = 50


def link_ports(instance: int) -> dict[str, tuple[int, int]]:
    """Link name -> (local port, remote port) of SITL instance ``instance``."""
    api_remote = API_REMOTE_PORT + instance if instance <= 9 else API_REMOTE_PORT + 9
    return {
        "api": (API_LOCAL_PORT + instance, api_remote),
        "gcs": (GCS_LOCAL_PORT + instance, GCS_REMOTE_PORT),
    }


class MavlinkEndpoint:
    """All MAVLink traffic of one vehicle (see module docstring)."""

    def __init__(
        self,
        services: VehicleServices,
        instance: int = 0,
        options: LinkOptions | None = None,
        on_packet: Callable[[bytes, bool], None] | None = None,
        timeline: MavlinkTimeline | None = None,
    ) -> None:
        options = LinkOptions() if options is None else options
        #: The wall clock and sockets as this side sees them, recorded or replayed.
        self.timeline = MavlinkTimeline() if timeline is None else timeline
        #: The simulation step now (the process sets it to its scheduler's).
        self.step: Callable[[], int] = lambda: 0
        self.options = options
        self.services = services
        self._live_topics = services.topics
        #: What messages are built from: the live topics, or one tick's snapshot of them.
        self.topics: VehicleTopics = services.topics
        self.inbox = services.inbox
        self.outbox = services.outbox
        self.instance = instance
        self.sysid = instance + 1
        self.links: dict[str, UdpLink] = {}
        key = None if options.signing_key_file is None else read_key_file(options.signing_key_file)
        state_file = None
        if options.signing_state_dir is not None:
            state_file = Path(options.signing_state_dir) / SIGNING_STATE_FILE
        #: MAVLink 2 signing, shared by both links (``autopilot.mavlink.signing``).
        self.signing = VehicleSigning(state_file, key, link_id=instance % 256)
        try:
            for name, (local, remote) in link_ports(instance).items():
                if isinstance(self.timeline, ReplayTimeline):
                    link = ReplayLink(
                        name, (options.remote_host, remote), self.sysid, self.timeline,
                        on_packet=on_packet, signing=self.signing,
                    )  # fmt: skip
                else:
                    link = UdpLink(
                        name, local, (options.remote_host, remote), self.sysid,
                        bind_host=options.bind_host, on_packet=on_packet,
                        impairment=options.impairment, signing=self.signing,
                        timeline=self.timeline,
                    )  # fmt: skip
                self.links[name] = link
        except OSError:
            self.close()
            raise
        self.streams = {
            "api": telemetry.StreamTable(telemetry.ONBOARD_RATES),
            "gcs": telemetry.StreamTable(telemetry.NORMAL_RATES),
        }
        self.link_requests = LinkRequests(self)
        self.missions = MissionService(self, services.missions)
        self.logs = LogTransferService(services.files_root, clock=self.timeline.now)
        #: MAVLink FTP over the instance's folder, and the metadata files it serves.
        self.ftp = FtpService(self.links, services.files_root, clock=self.timeline.now)
        self.component_metadata = component_metadata_for(services.files_root, services.params)
        #: The gimbal's streams (``autopilot.mavlink.gimbal_manager``), when there is one.
        self.gimbal_streams = GimbalStreams(self.timeline.now)
        self.params = ParamService(
            services.params,
            on_change=services.on_param_change,
            say=services.outbox.say,
            save=services.save_params,
            clock=self.timeline.now,
        )
        #: Simulated seconds per wall second lately (as the last tick was told).
        self.speed_factor = 0.0
        #: The MAVLink shell (SERIAL_CONTROL), PX4's nsh.
        self.shell = MavlinkShell(
            Console(services, self.params, self._param_broadcast, self.timeline.now,
                    lambda: self.speed_factor),
            self.sysid, self.timeline.now,
        )  # fmt: skip
        self.unix_start_s = time.time()
        #: The camera's own component (id 100) when the vehicle has a camera.
        self.camera: CameraComponent | None = None
        if services.camera is not None:
            self.camera = CameraComponent(
                services.camera, services.video, self.links, self._live_topics,
                self.timeline.now, lambda: self.unix_start_s,
            )  # fmt: skip
        #: Called with ``shortest_stream_interval_s`` whenever a stream's interval is set
        #: (the process runs the MAVLink task at least that often).
        self.on_stream_intervals: Callable[[float], None] = lambda _interval_s: None
        #: AUTOPILOT_VERSION's git hashes, read once at start (``software`` may ask git).
        self.custom_versions = telemetry.custom_versions(services.software())
        self._home_version_sent = 0
        self._statustext_id = 0
        self.commands_received = 0
        self._signature: tuple | None = None
        self._mission_progress: tuple | None = None
        #: Wall time (monotonic s) of the last heartbeat sent on each link (from the
        #: first call on).
        self._heartbeat_wall_s: dict[str, float] = {}
        #: Stream messages built this tick, sent on every link that streams them.
        self._built: dict[int, object] = {}

    def _begin(self, kind: bytes, speed_factor: float = 0.0) -> float:
        """Open one call on the timeline (see ``autopilot.mavlink.timeline``); its wall
        time."""
        now = self.timeline.begin(kind, self.step(), list(self.links.values()), speed_factor)
        if not self._heartbeat_wall_s:
            self._heartbeat_wall_s = dict.fromkeys(self.links, now)
        return now

    def close(self) -> None:
        if self.links:
            self._begin(CLOSE)
        try:
            for link in self.links.values():
                link.close()
        finally:
            self.timeline.end()
            self.timeline.finish(self.step())
        self.signing.close()
        if hasattr(self, "ftp"):  # not yet made when a link's port was taken
            self.ftp.close()

    def flush(self) -> None:
        """Send what the links have queued."""
        for link in self.links.values():
            link.flush()

    def fileno_list(self) -> list[int]:
        return [link.fileno() for link in self.links.values()]

    def shortest_stream_interval_s(self) -> float:
        """The shortest interval of any stream on any link (s of simulated time): the
        MAVLink task runs at least this often to keep every stream's rate."""
        return min(table.shortest_interval_s for table in self.streams.values())

    def stream_intervals_changed(self) -> None:
        """A client set a stream's interval: tell ``on_stream_intervals``."""
        self.on_stream_intervals(self.shortest_stream_interval_s())

    def next_release_s(self) -> float | None:
        """Wall time (monotonic s) a datagram held by a link's impairment is next due,
        either way (None: none held); ``poll`` then delivers it."""
        times = [
            t
            for link in self.links.values()
            if link.impaired is not None and (t := link.impaired.next_due()) is not None
        ]
        return min(times) if times else None

    # -- outbound -------------------------------------------------------------------------

    def can_build(self, msg_id: int) -> bool:
        return (
            msg_id in telemetry.STREAMABLE
            or msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            or msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
            or (
                msg_id in (MAVLINK_MSG_ID_COMPONENT_METADATA, MAVLINK_MSG_ID_COMPONENT_INFORMATION)
                and self.component_metadata is not None
            )
            or (msg_id in GIMBAL_BUILDERS and self.topics.gimbal_status is not None)
        )

    def build(self, msg_id: int, link: UdpLink):
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return telemetry.autopilot_version(link.mav, self.sysid, self.custom_versions)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            return telemetry.system_time(link.mav, self.topics, self.unix_start_s)
        if msg_id == MAVLINK_MSG_ID_COMPONENT_METADATA:
            return self.component_metadata.component_metadata(int(self.topics.time_s * 1000))
        if msg_id == MAVLINK_MSG_ID_COMPONENT_INFORMATION:
            return self.component_metadata.component_information(int(self.topics.time_s * 1000))
        if msg_id in GIMBAL_BUILDERS:
            return GIMBAL_BUILDERS[msg_id](link.mav, self.topics.gimbal_status)
        return telemetry.STREAMABLE[msg_id][1](link.mav, self.topics)

    def send_message_id(
        self,
        msg_id: int,
        link: UdpLink,
        to: Address | None = None,
        addresses: list[Address] | None = None,
    ) -> None:
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and to is None:
            self._heartbeat_wall_s[link.name] = self.timeline.now()
        msg = self._built.get(msg_id) if addresses is not None else None
        if msg is None:
            msg = self.build(msg_id, link)
            if msg is None:
                return
            if addresses is not None:
                self._built[msg_id] = msg  # the same message on the other link this tick
        # Packed when the link flushes, where a value its field cannot carry drops the
        # message with one line on stderr (``UdpLink.flush``).
        link.send(msg, to, addresses)

    def send_heartbeats(self) -> None:
        """One heartbeat on every link (also sent before the first simulation step)."""
        self._begin(HEARTBEATS)
        try:
            for link in self.links.values():
                self.send_message_id(mavlink.MAVLINK_MSG_ID_HEARTBEAT, link)
            self.flush()
        finally:
            self.timeline.end()

    def _state_signature(self) -> tuple:
        return self.topics.status_signature

    def tick(self, speed_factor: float = 0.0) -> None:
        """Send what is due at the vehicle's simulated time.

        Beyond the streams: a change of arming, mode, landed state or armability is sent at
        once (SYS_STATUS, EXTENDED_SYS_STATE and HEARTBEAT: MAVSDK publishes health only on
        heartbeats), and a heartbeat goes out at least once a wall-clock second, so that a
        client does not time the vehicle out when it runs slower than real time.
        """
        wall_s = self._begin(TICK, speed_factor)
        self.speed_factor = speed_factor
        try:
            self._tick(wall_s)
        finally:
            self.timeline.end()

    def _tick(self, wall_s: float) -> None:
        sim_s = self.topics.time_s
        self.send_acks()
        self._send_status_texts()
        self.topics = TopicSnapshot(self._live_topics)
        try:
            self._send_state_and_streams(sim_s, wall_s)
        finally:
            self.topics = self._live_topics
            self._built.clear()
        self.params.tick()
        self.missions.tick()
        self.shell.tick()
        self.logs.tick()
        self.ftp.tick()
        if self.camera is not None:
            self.camera.tick()
        self.gimbal_streams.tick(self.topics.gimbal_status, self.links.values())
        self._send_mission_progress()
        self.signing.checkpoint()
        self.flush()

    def _send_state_and_streams(self, sim_s: float, wall_s: float) -> None:
        signature = self._state_signature()
        if signature != self._signature:
            self._signature = signature
            for link in self.links.values():
                for msg_id in _STATE_MESSAGES:
                    self.send_message_id(msg_id, link)
        else:
            # At least one a wall second on each link, also when the simulation runs
            # slower than real time (the stream is at 1 Hz of simulated time).
            for link in self.links.values():
                if wall_s - self._heartbeat_wall_s[link.name] > 1.0:
                    self.send_message_id(mavlink.MAVLINK_MSG_ID_HEARTBEAT, link)
                    # ... in place of the stream's next one, not beside it.
                    beat = self.streams[link.name].streams["HEARTBEAT"]
                    if beat.interval_s is not None:
                        beat.next_sim_s = sim_s + beat.interval_s
        home_version = self.topics.home_version
        if home_version and home_version != self._home_version_sent:
            self._home_version_sent = home_version
            for link in self.links.values():
                self.send_message_id(mavlink.MAVLINK_MSG_ID_HOME_POSITION, link)
        for name, link in self.links.items():
            if link.probe_due():
                link.send(telemetry.heartbeat(link.mav, self.topics), link.remote)
            table = self.streams[name]
            if not link.has_receiver():
                # Streams are built only for a link someone receives; its heartbeat always
                # goes (a listener that has not spoken yet learns of the vehicle from it).
                if table.heartbeat_due(sim_s, wall_s):
                    self.send_message_id(mavlink.MAVLINK_MSG_ID_HEARTBEAT, link)
                continue
            due = table.due(sim_s, wall_s)
            if not due:
                continue
            addresses = link.stream_destinations()
            for stream in due:
                msg_id = telemetry.NAME_TO_ID[stream]
                if stream == "HEARTBEAT":
                    self.send_message_id(msg_id, link)
                else:
                    self.send_message_id(msg_id, link, addresses=addresses)

    def send_mission_current(self) -> None:
        for link in self.links.values():
            self.send_message_id(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, link)

    def _send_mission_progress(self) -> None:
        """MISSION_ITEM_REACHED per item done, and MISSION_CURRENT as soon as it changes."""
        reached = self.outbox.items_reached
        while reached:
            seq = reached.popleft()
            for link in self.links.values():
                link.send(link.mav.mission_item_reached_encode(seq))
        m = self.topics.mission_result
        progress = (m.current, m.total, m.state)
        if progress != self._mission_progress:
            self._mission_progress = progress
            self.send_mission_current()

    def _send_status_texts(self) -> None:
        messages = self.outbox.log_messages
        while messages:
            severity, text = self.outbox.take_log_message()
            data = text.encode("ascii", errors="replace")
            chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
            if len(chunks) > 1:
                self._statustext_id = self._statustext_id % 65535 + 1
                msg_id = self._statustext_id
            else:
                msg_id = 0
            for link in self.links.values():
                for seq, chunk in enumerate(chunks or [b""]):
                    link.send(link.mav.statustext_encode(int(severity), chunk, msg_id, seq))

    # -- inbound --------------------------------------------------------------------------

    def poll(self) -> int:
        """Read and answer everything waiting on the links; returns the messages handled."""
        self._begin(POLL)
        try:
            return self._poll()
        finally:
            self.timeline.end()

    def _poll(self) -> int:
        handled = 0
        for link in self.links.values():
            for msg, addr in link.receive():
                handled += 1
                try:
                    self._dispatch(msg, addr, link)
                except Exception as exc:  # one message fails, never the vehicle
                    # A message whose fields make no sense (NaN where an int is needed...)
                    link.report_once(f"{msg.get_type()} not handled", exc)
            link.flush()
        return handled

    def _for_camera(self, msg) -> bool:
        """Addressed to the camera's component of this system."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return tc == CAMERA_COMPONENT_ID and ts in (0, self.sysid)

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, mavlink.MAV_COMP_ID_AUTOPILOT1)

    def _dispatch(self, msg, addr: Address, link: UdpLink) -> None:
        if self.camera is not None and self._for_camera(msg):
            self.camera.handle(msg, addr, link)
            return
        if not self._for_us(msg):
            return
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        inbox, now = self.inbox, self.topics.time_s
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(decode(msg, (link.name, addr, src)), link)
        elif kind == "PARAM_REQUEST_LIST":
            self.params.request_list(self._param_reply(link, addr), (link.name, addr))
        elif kind == "PARAM_REQUEST_READ":
            self.params.request_read(
                msg, self._param_reply(link, addr), self._param_error(link, addr, src)
            )
        elif kind == "PARAM_SET":
            self.params.set(msg, self._param_broadcast, self._param_error(link, addr, src))
        elif kind == "SET_MODE":
            self._set_mode_message(msg, (link.name, addr, src))
        elif kind == "PING" and msg.target_system == 0:
            link.send(link.mav.ping_encode(msg.time_usec, msg.seq, *src), addr)
        elif kind.startswith("MISSION_"):
            self.missions.handle(msg, addr, link)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self.ftp.handle(msg, addr, link)
        elif kind.startswith("LOG_"):
            self.logs.handle(msg, addr, link)
        elif kind == "SERIAL_CONTROL":
            self.shell.handle(msg, addr, link, src)
        elif kind == "MANUAL_CONTROL":
            if msg.target != self.sysid:
                return  # PX4 takes sticks addressed to it only (a blank message has 0)
            inbox.manual = ManualControlSetpoint(
                now, msg.x / 1000.0, msg.y / 1000.0, msg.z / 1000.0, msg.r / 1000.0
            )
        elif kind in offboard.DECODERS:
            try:
                decoder = offboard.DECODERS[kind]
                setpoint = decoder(msg, self.topics, inbox.offboard, self.services.hover_thrust)
            except offboard.InvalidSetpointError:
                return  # corrupt: as if it never came (the offboard timeout still runs)
            inbox.offboard = setpoint
        elif kind == "FOLLOW_TARGET":
            # est_capabilities bit 1: the velocity is valid.
            vel = tuple(msg.vel[:3]) if msg.est_capabilities & 2 else None
            inbox.follow_targets.append(
                FollowTarget(now, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt, vel)
            )
        elif kind in ("GIMBAL_MANAGER_SET_ATTITUDE", "GIMBAL_MANAGER_SET_PITCHYAW"):
            setpoint = setpoint_from(msg, now)
            if setpoint is not None:
                inbox.gimbal_setpoints.append(setpoint)
        elif kind == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_GCS:
            inbox.gcs_heartbeats += 1
        elif kind == "SETUP_SIGNING" and msg.target_system == self.sysid:
            said = self.signing.setup(msg, self.topics.vehicle_status.armed)
            if said is not None:
                self.outbox.say(4 if " not " in said else 6, said)
        # HEARTBEAT from ground stations, REQUEST_DATA_STREAM (legacy; the default streams
        # stay on) and anything else need no answer.

    def _command(self, cmd: VehicleCommand, link: UdpLink) -> None:
        """Answer a request about the link at once; pass anything else to the flight stack."""
        self.commands_received += 1
        if not self.link_requests.answers(cmd.command):
            self.inbox.submit(cmd)
            return
        result, follow_up = self.link_requests.answer(cmd, link)
        self._send_ack(cmd, int(result), heartbeat=False)
        if follow_up is not None:
            follow_up()

    def _set_mode_message(self, msg, reply_to: tuple) -> None:
        if int(msg.base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.inbox.submit(set_mode_command(msg, reply_to))
            return
        cmd = VehicleCommand(mavlink.MAV_CMD_DO_SET_MODE, (0.0,) * 4, reply_to=reply_to,
                             ack_as=mavlink.MAVLINK_MSG_ID_SET_MODE)  # fmt: skip
        self._send_ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)

    def _send_ack(
        self, cmd: VehicleCommand, result: int, progress: int = 0, heartbeat: bool = True
    ) -> None:
        """COMMAND_ACK for ``cmd`` to its sender; then the status texts and (for what the
        flight stack answered) a heartbeat, so that what the command said and a changed
        mode reach the client right after it."""
        name, addr, (sysid, compid) = cmd.reply_to
        link = self.links[name]
        link.send(
            link.mav.command_ack_encode(
                cmd.ack_as,
                result,
                progress=progress,
                target_system=sysid,
                target_component=compid,
            ),
            addr,
        )
        self._send_status_texts()
        if heartbeat:
            link.send(telemetry.heartbeat(link.mav, self.topics), addr)

    def send_acks(self) -> None:
        """The flight stack's answers to the commands it took (and what follows them)."""
        acks = self.outbox.acks
        while acks:
            ack = acks.popleft()
            self.shell.take_ack(ack)  # a shell's command: its result is for the shell
            cmd = ack.command
            if cmd.ack_as is not None and cmd.reply_to is not None:
                self._send_ack(cmd, int(ack.result), ack.progress)
            if ack.mission is not None:
                # The mission as the command left it (a DO_JUMP set current may already
                # have jumped on by now).
                for link in self.links.values():
                    link.send(telemetry.mission_current_of(link.mav, ack.mission))

    def _param_reply(self, link: UdpLink, addr: Address):
        def reply(name: str) -> None:
            link.send(self.params.value_message(link.mav, name), addr)

        return reply

    def _param_error(self, link: UdpLink, addr: Address, src: tuple[int, int]):
        def error(name: str, index: int, code: int) -> None:
            param_id = name.encode("ascii", "replace")[:16]
            link.send(link.mav.param_error_encode(*src, param_id, index, code), addr)

        return error

    def _param_broadcast(self, name: str) -> None:
        for link in self.links.values():
            link.send(self.params.value_message(link.mav, name))
