"""The MAVLink shell: SERIAL_CONTROL on device SHELL, as PX4's nsh over MAVLink.

What MAVSDK's ``shell``, QGroundControl's MAVLink console, PX4's ``mavlink_shell.py`` and
MAVProxy's ``nsh`` module rely on (PX4's ``mavlink_receiver`` and ``mavlink_shell``):

- A SERIAL_CONTROL with device ``SERIAL_CONTROL_DEV_SHELL`` (10) and without the REPLY
  flag carries up to 70 bytes typed into the shell (``count`` of them); one flagged REPLY
  is someone's answer and is ignored, as are other devices (PX4 has no NAK for them). The
  first one from a requester starts its shell: nsh's greeting and prompt ``nsh> ``.
- The shell answers in SERIAL_CONTROL flagged REPLY, device SHELL, at most 70 bytes each,
  to the requester's address only, its system and component in the message's target
  extension (as PX4 v1.16; pymavlink's dialect may not know those fields and reads the
  rest as usual); PX4 leaves the unused data bytes zero, and so does this.
- A message without RESPOND and without data ends its shell (``mavlink_shell.py``'s
  close). Data without RESPOND is typed in and what the shell prints meanwhile is
  dropped, as PX4's (whose shell reads what was written, then ends): a script that sends
  commands without reading the answers still has them run. PX4 then starts a new shell
  for the next message, which loses the first part of a command MAVSDK splits over
  several messages (RESPOND on the last one only); here the shell stays, so that the
  whole line runs. EXCLUSIVE, BLOCKING and MULTI are accepted and, as PX4, not acted on;
  the answer is always sent until none is left, ``CHUNKS_PER_S`` messages a wall second
  at most.
- Line editing as NuttX's readline: printable characters are echoed as typed, backspace
  or DEL erases one (echo ``\\b`` and erase-to-end-of-line), ``\\n`` or ``\\r`` (``\\r\\n``
  once) runs the line, the arrow keys up and down step through the last lines, other
  control characters are dropped; each prompt is followed by erase-to-end-of-line, as
  readline writes it (MAVSDK removes that sequence from what it passes on).

One shell per requester (its link, address, system and component id), ``MAX_SESSIONS`` at
most (a new requester beyond them ends the one idle longest). Input typed while a command
runs waits for it, except that any key ends ``listener`` and ``top`` (as PX4's do). The
commands themselves are ``autopilot.mavlink.console``'s.
"""

from __future__ import annotations

import struct
import sys
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.console import Console, Output, log_line

DEVICE = mavlink.SERIAL_CONTROL_DEV_SHELL
#: Bytes of data in one SERIAL_CONTROL.
CHUNK = 70
PROMPT = "nsh> "
#: VT100 erase to end of line, which readline writes at the start of every line.
ERASE_EOL = "\x1b[K"
#: What a backspace echoes: back one, erase to the end of the line.
BACKSPACE_ECHO = "\b" + ERASE_EOL
#: The longest line the shell takes (characters beyond are dropped).
MAX_LINE = 256
#: Lines kept for the arrow keys.
HISTORY_KEPT = 50
#: Output held for a requester at most (bytes; beyond this what follows is dropped).
MAX_OUTPUT = 1 << 20
#: A running command waits while this much of its output is not sent yet (bytes), as
#: nsh's commands block on a full pipe: ``listener`` never runs ahead of the link.
OUTPUT_BACKLOG = 4096
#: Input typed ahead while a command runs, kept at most (bytes; beyond this, dropped).
MAX_PENDING = 4096
#: SERIAL_CONTROL payload bytes before its MAVLink 2 extension (target system, component).
_BASE_PAYLOAD = 79

_ESC, _BS, _DEL = 0x1B, 0x08, 0x7F


class ShellReply(mavlink.MAVLink_serial_control_message):
    """One answer of the shell: up to 70 bytes of its output for ``target`` (system,
    component), packed with the target extension this pymavlink dialect may lack."""

    def __init__(self, data: bytes, target: tuple[int, int]) -> None:
        padded = data.ljust(CHUNK, b"\0")
        super().__init__(DEVICE, mavlink.SERIAL_CONTROL_FLAG_REPLY, 0, 0, len(data), list(padded))
        self.payload_data = padded
        self.target = target

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack("<IHBBB70s", 0, 0, DEVICE, self.flags, self.count, self.payload_data)
        if not force_mavlink1:  # MAVLink 1 has no extensions
            payload += bytes(self.target)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


class ShellSession:
    """One requester's shell: its line editor, the command running and its output."""

    def __init__(self, console: Console, greeting: str) -> None:
        self.console = console
        self.output = bytearray()
        #: Whether the requester's latest message asked for answers (RESPOND); what the
        #: shell prints while not is dropped.
        self.respond = True
        self.ended = False
        self._line: list[str] = []
        self._history: deque[str] = deque(maxlen=HISTORY_KEPT)
        self._history_at = 0
        self._escape = 0
        self._after_cr = False
        self._pending: deque[int] = deque()
        self._job: Output | None = None
        self._job_name = ""
        self._job_stops_on_input = False
        self._write(greeting + PROMPT + ERASE_EOL)

    def _write(self, text: str) -> None:
        room = MAX_OUTPUT - len(self.output)
        if room > 0:
            self.output += text.encode("ascii", errors="replace")[:room]

    def feed(self, data: bytes) -> None:
        """Take what the requester typed."""
        self._pending.extend(data[: MAX_PENDING - len(self._pending)])
        self._process()

    def tick(self) -> None:
        """Let the running command go on, then take what waits of the input."""
        if self._job is not None and len(self.output) < OUTPUT_BACKLOG:
            self._drive()
        self._process()

    def _process(self) -> None:
        while self._pending and not self.ended:
            if self._job is not None:
                if not self._job_stops_on_input:
                    return  # typed ahead: read when the command is done
                self._pending.popleft()  # the key that ends it
                self._job.close()
                self._finish()
                continue
            self._edit(self._pending.popleft())

    def _edit(self, ch: int) -> None:
        after_cr, self._after_cr = self._after_cr, ch == 0x0D
        if self._escape:
            if ch == ord("[") and self._escape == 1:
                self._escape = 2
                return
            self._escape = 0
            if ch in (ord("A"), ord("B")):
                self._recall(-1 if ch == ord("A") else 1)
            return
        if ch == _ESC:
            self._escape = 1
        elif ch in (_BS, _DEL):
            if self._line:
                self._line.pop()
                self._write(BACKSPACE_ECHO)
        elif ch in (0x0A, 0x0D):
            if ch == 0x0A and after_cr:
                return  # the \n of a \r\n
            self._write("\n")
            line, self._line = "".join(self._line), []
            self._run(line)
        elif 0x20 <= ch < 0x7F and len(self._line) < MAX_LINE:
            self._line.append(chr(ch))
            self._write(chr(ch))

    def _recall(self, step: int) -> None:
        """The arrow keys: replace the line by an earlier (-1) or later (+1) one."""
        if not self._history:
            return
        self._history_at = min(max(self._history_at + step, 0), len(self._history))
        self._write(BACKSPACE_ECHO * len(self._line))
        recalled = self._history[self._history_at] if self._history_at < len(self._history) else ""
        self._line = list(recalled)
        self._write(recalled)

    def _run(self, line: str) -> None:
        if line.strip() and (not self._history or self._history[-1] != line):
            self._history.append(line)
        self._history_at = len(self._history)
        words = self.console.words(line)
        if not words:
            self._write(PROMPT + ERASE_EOL)
            return
        if words[0] == "exit":
            self.ended = True
            return
        self._job_name = words[0]
        self._job_stops_on_input = self.console.stops_on_input(words)
        try:
            self._job = self.console.run(words)
        except Exception as exc:  # a command's fault fails that command alone
            self._fail(exc)
            return
        self._drive()

    def _drive(self) -> None:
        """Run the command until it waits for the next tick or ends."""
        job = self._job
        try:
            while (text := next(job)) is not None:
                self._write(text)
        except StopIteration:
            self._finish()
        except Exception as exc:  # a command's fault fails that command alone
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        print(f"shell: {self._job_name} failed: {exc!r}", file=sys.stderr)
        self._write(log_line("ERROR", self._job_name, f"command failed: {exc}"))
        self._finish()

    def _finish(self) -> None:
        self._job = None
        self._write(PROMPT + ERASE_EOL)

    def take_output(self, n: int) -> bytes:
        chunk = bytes(self.output[:n])
        del self.output[:n]
        return chunk


class MavlinkShell:
    """The shells of one vehicle (see module docstring): ``handle`` takes SERIAL_CONTROL,
    ``tick`` lets commands go on and sends what they printed."""

    #: Shells kept at most (one per requester).
    MAX_SESSIONS = 4
    #: SERIAL_CONTROL answers sent per wall second at most (all shells together) ...
    CHUNKS_PER_S = 2000.0
    #: ... and at once at most.
    BURST = 50

    def __init__(self, console: Console, sysid: int, clock: Callable[[], float]) -> None:
        self.console = console
        self.sysid = sysid
        #: The wall clock (monotonic s) that paces the answers.
        self.clock = clock
        #: requester -> (its session, the link and address its answers go to).
        self.sessions: OrderedDict[Hashable, tuple[ShellSession, object, object]] = OrderedDict()
        self._tokens = float(self.BURST)
        self._tokens_at = clock()

    def _for_us(self, msg) -> bool:
        """Whether the message's targets (a MAVLink 2 extension pymavlink's dialect may not
        decode) are this vehicle's autopilot or broadcast."""
        frame = bytes(msg.get_msgbuf())
        if not frame or frame[0] != mavlink.PROTOCOL_MARKER_V2:
            return True
        payload = frame[10 : 10 + frame[1]]
        target_system = payload[_BASE_PAYLOAD] if len(payload) > _BASE_PAYLOAD else 0
        target_component = payload[_BASE_PAYLOAD + 1] if len(payload) > _BASE_PAYLOAD + 1 else 0
        return target_system in (0, self.sysid) and target_component in (
            0, mavlink.MAV_COMP_ID_AUTOPILOT1,
        )  # fmt: skip

    def handle(self, msg, addr, link, src: tuple[int, int]) -> None:
        """One SERIAL_CONTROL from ``src`` at ``addr`` on ``link``."""
        if int(msg.device) != DEVICE or int(msg.flags) & mavlink.SERIAL_CONTROL_FLAG_REPLY:
            return
        if not self._for_us(msg):
            return
        requester = (link.name, addr, src)
        count = min(int(msg.count), CHUNK)
        respond = bool(int(msg.flags) & mavlink.SERIAL_CONTROL_FLAG_RESPOND)
        if not respond and count == 0:
            self.sessions.pop(requester, None)  # the client closes its shell
            return
        entry = self.sessions.pop(requester, None)
        if entry is None:
            if len(self.sessions) >= self.MAX_SESSIONS:
                self.sessions.popitem(last=False)
            entry = (ShellSession(self.console, self._greeting()), link, addr)
        self.sessions[requester] = entry
        session = entry[0]
        session.respond = respond
        session.feed(bytes(msg.data[:count]))
        self._send()

    def _greeting(self) -> str:
        """What nsh says when it starts."""
        sw = self.console.services.software()
        return f"\nNuttShell (NSH) {sw.name} {sw.version}".rstrip() + "\n"

    def take_ack(self, ack) -> bool:
        """Keep the result of a command a shell submitted; whether it was one."""
        return self.console.take_ack(ack)

    def tick(self) -> None:
        """Let running commands go on and send what the shells printed."""
        for session, _, _ in list(self.sessions.values()):
            session.tick()
        self._send()

    def _send(self) -> None:
        now = self.clock()
        self._tokens = min(self._tokens + (now - self._tokens_at) * self.CHUNKS_PER_S, self.BURST)
        self._tokens_at = now
        for requester, (session, link, addr) in list(self.sessions.items()):
            if not session.respond:
                session.output.clear()  # nobody reads it (PX4's shell writes to no one)
            while session.output and self._tokens >= 1.0:
                self._tokens -= 1.0
                link.send(ShellReply(session.take_output(CHUNK), requester[2]), addr)
            if session.ended and not session.output:
                self.sessions.pop(requester, None)
