"""The bridge and the emulator as separate OS processes on vcan0, as a user starts them.

Every process goes through the CLI (`python -m hil.cli ...`), never an import: what is
tested is what `hil emulate --bus socketcan:vcan0` and `hil run --bus socketcan:vcan0` do.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can

BUS = "socketcan:vcan0"
PERIOD_S = 0.001
# Inside User-Mode Linux a cycle costs milliseconds of wall time (slow system calls, one
# CPU for both processes, and a host that may be busy), so wall-clock supervision gets
# seconds of room; robot time is unchanged, so the trips still come after the stated cycles.
SLOW_BUS_SETS = [
    "loop.recv_timeout_s=1.0",
    "loop.startup_timeout_s=60",
    "protocol.consumer_heartbeat_ms=5000",
    "protocol.heartbeat_timeout_ms=10000",
]
RPDO1 = 0x200
CW_ENABLE_OPERATION = 0x000F


def finish(bridge: subprocess.Popen[str], timeout_s: float = 600) -> str:
    """The bridge's output once it has ended (killed if it has not within timeout_s)."""
    try:
        out, _ = bridge.communicate(timeout=timeout_s)
    finally:
        if bridge.poll() is None:
            bridge.kill()
    return out


def hil(*args: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


def set_args(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


class Emulator:
    """`hil emulate` in its own process; stop() returns its exit code and final JSON line."""

    READY = "hil emulate:"

    @staticmethod
    def command(sets: list[str]) -> list[str]:
        return hil("emulate", "--bus", BUS, *set_args(sets))

    def __init__(self, sets: list[str] = (), timeout_s: float = 60.0) -> None:
        self.proc = subprocess.Popen(self.command([*SLOW_BUS_SETS, *sets]),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr: list[str] = []
        ready = threading.Event()

        def pump() -> None:
            assert self.proc.stderr is not None
            for line in self.proc.stderr:
                self.stderr.append(line)
                if line.startswith(self.READY):
                    ready.set()
            ready.set()

        threading.Thread(target=pump, daemon=True).start()
        if not ready.wait(timeout_s) or self.proc.poll() is not None:
            self.proc.kill()
            raise RuntimeError(f"{self.READY} did not come up: {''.join(self.stderr)}")

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(30)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 30.0) -> tuple[int, dict | None]:
        """Signal the emulator; its last stdout line is the JSON of its drives (None if absent)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=timeout_s)
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        return self.proc.returncode, json.loads(lines[-1]) if lines else None

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def start_bridge(log: Path, duration_s: float, pacing: str = "lockstep", sets: list[str] = (),
                 extra: list[str] = ()) -> subprocess.Popen[str]:
    """`hil run` on vcan0; stdout and stderr together (its summary table, or the error)."""
    args = hil("run", "--bus", BUS, "--pacing", pacing, "--duration", str(duration_s), "--log", str(log),
               "--no-progress", *extra, *set_args([*SLOW_BUS_SETS, *sets]))
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def inspect(log: Path) -> dict:
    out = subprocess.run(hil("inspect", str(log), "--json"), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def export_candump(log: Path, out: Path) -> list[can.Message]:
    r = subprocess.run(hil("export", str(log), "--format", "candump", "--out", str(out)),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return list(can.LogReader(str(out)))


def wait_for_control(bridge: subprocess.Popen[str], timeout_s: float = 120.0, frames: int = 20) -> None:
    """Block until the bridge has sent `frames` torque frames with 'enable operation'."""
    node1 = RPDO1 + 1
    with can.Bus(interface="socketcan", channel="vcan0",
                 can_filters=[{"can_id": node1, "can_mask": 0x7FF, "extended": False}]) as bus:
        deadline = time.monotonic() + timeout_s
        seen = 0
        while seen < frames:
            if time.monotonic() > deadline or bridge.poll() is not None:
                if bridge.poll() is None:
                    bridge.kill()
                out, _ = bridge.communicate()
                raise TimeoutError(f"the bridge never enabled the drives (exit {bridge.returncode}): {out}")
            msg = bus.recv(1.0)
            if msg is not None and int.from_bytes(msg.data[:2], "little") == CW_ENABLE_OPERATION:
                seen += 1


def in_uml() -> bool:
    return os.environ.get("HIL_VCAN") == "uml"
