"""can-utils' candump as an independent witness of what crossed vcan0.

candump runs line-buffered (stdbuf) so that sentinel frames show when it is listening and
when it has written everything sent before the stop sentinel.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import can

SENTINEL_ID = 0x7FF  # outside every id of the SR-800 profile
RCVBUF = 64 << 20


class Candump:
    """`candump -L vcan0 > path` between start and stop, framed by sentinel frames."""

    def __init__(self, path: Path, channel: str = "vcan0") -> None:
        self.path = path
        self.channel = channel
        self.proc: subprocess.Popen[bytes] | None = None

    def _sync(self, tag: int, timeout_s: float = 30.0) -> None:
        """Send a sentinel until candump has written it: everything before is in the file."""
        marker = f"{SENTINEL_ID:03X}#{tag:016X}"
        with can.Bus(interface="socketcan", channel=self.channel) as bus:
            deadline = time.monotonic() + timeout_s
            while marker not in self.path.read_text():
                if time.monotonic() > deadline:
                    raise TimeoutError(f"candump never wrote {marker}")
                bus.send(can.Message(arbitration_id=SENTINEL_ID, data=tag.to_bytes(8, "big"),
                                     is_extended_id=False))
                time.sleep(0.05)

    def start(self) -> Candump:
        out = self.path.open("wb")
        # a big receive buffer (root: SO_RCVBUFFORCE): in UML candump shares one slow CPU with
        # the bridge and the emulator and would otherwise drop frames; -d reports any drop
        cmd = ["stdbuf", "-oL", "candump", "-L", "-d", "-r", str(RCVBUF), self.channel]
        self.proc = subprocess.Popen(cmd, stdout=out)
        out.close()
        self._sync(0xC0FFEE00)
        return self

    def stop(self) -> list[can.Message]:
        """Stop and return every frame captured, sentinels excluded."""
        assert self.proc is not None
        self._sync(0xC0FFEEFF)
        self.proc.terminate()
        self.proc.wait(10)
        text = self.path.read_text()
        assert "DROPCOUNT" not in text, "candump lost frames: " + text[text.index("DROPCOUNT"):][:200]
        frames = can.LogReader(str(self.path))
        return [m for m in frames if m.arbitration_id != SENTINEL_ID or m.is_error_frame]

    def __enter__(self) -> Candump:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
