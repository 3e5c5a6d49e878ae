"""The machine's own floor: `cyclictest` (Debian's rt-tests) with the loop's real-time settings.

    .venv/bin/python -m bench.cyclictest [--cycles N] [--other]

cyclictest sleeps to absolute deadlines on CLOCK_MONOTONIC, like the loop's pacer, and
measures each wake-up's lateness: what the kernel and the VM give a thread that does
nothing else. Run with the loop's period, SCHED_FIFO priority (or SCHED_OTHER), CPU and
mlockall, for as many cycles, it says how much of the loop's jitter is the machine's.
`--default-system` keeps cyclictest from holding /dev/cpu_dma_latency at 0, as the loop
does not either (that knob is measured on its own, `cpu_dma_latency` below).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import struct
import subprocess
import sys
from collections.abc import Iterator

import numpy as np

INSTALL_HINT = "cyclictest not found: apt-get install rt-tests"
_SAMPLE = re.compile(rb"^\s*\d+:\s*\d+:\s*(\d+)\s*$", re.MULTILINE)  # -v: thread:count:latency


def available() -> bool:
    return shutil.which("cyclictest") is not None


def command(cycles: int, period_us: int, priority: int | None, cpu: int | None,
            mlockall: bool = True) -> list[str]:
    """cyclictest with the loop's settings; `priority` None = SCHED_OTHER. Latencies in ns
    (-N), one line per wake-up (-v)."""
    args = ["cyclictest", "-q", "-v", "-N", "--default-system", "-i", str(period_us), "-l", str(cycles)]
    if priority is None:
        args += ["--policy=other", "-p", "0"]
    else:
        args += ["--policy=fifo", "-p", str(priority)]
    if cpu is not None:
        args += ["-a", str(cpu)]
    if mlockall:
        args.append("-m")
    return args


def run(cycles: int, period_us: int, priority: int | None, cpu: int | None,
        mlockall: bool = True, preexec_fn=None) -> dict:
    """One cyclictest run: the command and every wake-up latency (µs, float array)."""
    if not available():
        raise RuntimeError(INSTALL_HINT)
    args = command(cycles, period_us, priority, cpu, mlockall)
    timeout = cycles * period_us * 1e-6 * 3 + 60
    r = subprocess.run(args, capture_output=True, preexec_fn=preexec_fn, timeout=timeout)
    lat = np.array([int(m) for m in _SAMPLE.findall(r.stdout)], dtype=float) * 1e-3
    if r.returncode != 0 or lat.size == 0:
        tail = (r.stderr or r.stdout).decode(errors="replace").strip().splitlines()[-1:]
        raise RuntimeError(f"cyclictest exited {r.returncode}: {' '.join(tail)}")
    return {"command": " ".join(args), "latency_us": lat}


@contextlib.contextmanager
def cpu_dma_latency(us: int = 0) -> Iterator[bool]:
    """Hold /dev/cpu_dma_latency at `us` (PM QoS: no deep idle states) while inside; yields
    whether it took (needs root). The request ends when the file is closed."""
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
    except OSError:
        yield False
        return
    try:
        os.write(fd, struct.pack("i", us))
        yield True
    finally:
        os.close(fd)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--other", action="store_true", help="SCHED_OTHER instead of SCHED_FIFO")
    args = ap.parse_args()
    from bench.bench_cycle import pct
    from configs import load

    cfg = load(None)
    out = run(args.cycles, round(cfg.loop.period_s * 1e6), None if args.other else cfg.realtime.priority,
              cfg.realtime.cpu, cfg.realtime.mlockall)
    lat = out.pop("latency_us")
    print(json.dumps({**out, "latency_us": pct(lat),
                      "over_period": int((lat > cfg.loop.period_s * 1e6).sum())}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
