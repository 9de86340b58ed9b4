"""MAVProxy driven non-interactively (commands on its stdin) against a vehicle's GCS port.

MAVProxy is installed by the Makefile beside the venv (``.venv/mavproxy``) or found through
``PIDA_MAVPROXY_PATH``; tests that need it carry ``needs_mavproxy``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

MAVPROXY_DIR = Path(os.environ.get("PIDA_MAVPROXY_PATH", Path(sys.prefix) / "mavproxy"))
MAVPROXY = MAVPROXY_DIR / "bin" / "mavproxy.py"

needs_mavproxy = pytest.mark.skipif(
    not MAVPROXY.exists(), reason=f"MAVProxy not installed in {MAVPROXY_DIR}"
)


class MavproxySession:
    """One MAVProxy process on UDP port ``gcs_port`` of the vehicle, run in ``cwd``; its
    output is read a character at a time (a shell prompt ends without a newline)."""

    def __init__(self, gcs_port: int, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{gcs_port}",
             "--source-system=253", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=cwd, env={**os.environ, "PYTHONPATH": str(MAVPROXY_DIR)},
        )  # fmt: skip
        self._chunks: list[str] = []
        stdout = self.proc.stdout
        threading.Thread(
            target=lambda: self._chunks.extend(iter(lambda: stdout.read(1), "")), daemon=True
        ).start()

    @property
    def output(self) -> str:
        """Everything MAVProxy printed so far."""
        return "".join(self._chunks)

    @property
    def lines(self) -> list[str]:
        return self.output.splitlines()

    def wait_for(self, text: str, timeout_s: float = 30.0) -> None:
        """Wait until MAVProxy has printed ``text`` (an assertion error after
        ``timeout_s`` wall seconds, with its last output)."""
        deadline = time.monotonic() + timeout_s
        while text not in self.output:
            assert time.monotonic() < deadline, (
                f"MAVProxy never printed {text!r}:\n{self.output[-2000:]}"
            )
            time.sleep(0.1)

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> MavproxySession:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()
