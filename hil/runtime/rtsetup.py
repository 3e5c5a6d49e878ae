"""Real-time setup of the 1 kHz loop's thread, and an absolute-deadline sleep.

Each setting is applied, then read back: a SCHED_FIFO request can "succeed" and not take
effect when the login path did not apply rtprio limits (docs/design.md §11), so the report
states what the kernel says, not what was asked. Linux only; call from the loop's thread
(the scheduling policy is per thread).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource
import time
from dataclasses import dataclass, field
from typing import Any

from configs.schema import RealtimeConfig

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h> on x86, arm, riscv (not alpha/ppc/sparc)
CLOCK_MONOTONIC, TIMER_ABSTIME = 1, 1  # <time.h>; the clock of time.monotonic_ns()
RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)

_libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_clock_nanosleep = getattr(_libc, "clock_nanosleep", None)
if _clock_nanosleep is not None:
    _clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    _clock_nanosleep.restype = ctypes.c_int
# Preallocated so that the loop's sleep allocates no ctypes objects per cycle (one loop thread).
_deadline = _Timespec()
_deadline_ref = ctypes.byref(_deadline)


@dataclass
class RtReport:
    """What the real-time setup achieved: (name, ok, detail) per setting."""

    items: list[tuple[str, bool, str]] = field(default_factory=list)
    _undo: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def all_ok(self) -> bool:
        return all(ok for _, ok, _ in self.items)

    def add(self, name: str, ok: bool, detail: str) -> None:
        self.items.append((name, ok, detail))

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """For the log's metadata record: {name: {"ok": bool, "detail": str}}."""
        return {name: {"ok": ok, "detail": detail} for name, ok, detail in self.items}

    def format_lines(self) -> list[str]:
        """One console line per setting, failures loud."""
        return [f"{'ok  ' if ok else 'FAIL'} {name:<12} {detail}" for name, ok, detail in self.items]


def _rtprio_hint(priority: int) -> str:
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
    return (
        f"no CAP_SYS_NICE (euid {os.geteuid()}) / rtprio limit {limit} < {priority}"
        " — run as root or set rtprio in /etc/security/limits.conf"
        " (in a container: --cap-add SYS_NICE; cgroup v1: cpu.rt_runtime_us > 0)"
    )


def _policy_name(policy: int) -> str:
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    for name in ("SCHED_BATCH", "SCHED_IDLE"):
        if hasattr(os, name):
            names[getattr(os, name)] = name
    return names.get(policy & ~RESET_ON_FORK, f"policy {policy}")


def _apply_fifo(report: RtReport, priority: int) -> None:
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        report.add("sched_fifo", False, f"realtime.priority {priority} outside {lo}..{hi}")
        return
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | RESET_ON_FORK, os.sched_param(priority))
    except OSError as err:
        code = errno.errorcode.get(err.errno or 0, "error")
        hint = _rtprio_hint(priority) if err.errno == errno.EPERM else (err.strerror or "")
        report.add("sched_fifo", False, f"{code}: {hint}")
        return
    policy, prio = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    if policy & ~RESET_ON_FORK != os.SCHED_FIFO or prio != priority:
        report.add("sched_fifo", False, f"request accepted but policy is {_policy_name(policy)} prio {prio}")
        return
    report._undo["sched"] = before
    fork = ", reset on fork" if policy & RESET_ON_FORK else ""
    report.add("sched_fifo", True, f"SCHED_FIFO priority {prio}{fork}")


def _locked_kib() -> int | None:
    """VmLck of this process (kB) from /proc/self/status, None if unreadable."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmLck:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _apply_mlockall(report: RtReport) -> None:
    if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft // 1024} KiB"
        why = {
            errno.ENOMEM: f"RLIMIT_MEMLOCK {limit} too small — set memlock unlimited"
            " in /etc/security/limits.conf",
            errno.EPERM: "no CAP_IPC_LOCK — run as root or raise memlock in /etc/security/limits.conf",
        }.get(err, os.strerror(err))
        report.add("mlockall", False, f"{errno.errorcode.get(err, 'error')}: {why}")
        return
    report._undo["mlock"] = True
    locked = _locked_kib()
    if locked == 0:
        report.add("mlockall", False, "mlockall returned 0 but VmLck is 0 kB")
        return
    report.add("mlockall", True, "MCL_CURRENT|MCL_FUTURE" + (f", {locked} kB locked" if locked else ""))


def _apply_affinity(report: RtReport, cpu: int) -> None:
    allowed = os.sched_getaffinity(0)
    if cpu not in allowed:
        report.add("cpu_affinity", False, f"CPU {cpu} is not available (allowed: {sorted(allowed)})")
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as err:
        report.add("cpu_affinity", False, f"{errno.errorcode.get(err.errno or 0, 'error')}: {err.strerror}")
        return
    now = os.sched_getaffinity(0)
    report._undo["affinity"] = allowed
    report.add("cpu_affinity", now == {cpu}, f"pinned to CPU {cpu}" if now == {cpu} else f"affinity is {now}")


def _apply_gc(report: RtReport) -> None:
    report._undo["gc"] = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    report.add("gc_freeze", True, f"{gc.get_freeze_count()} objects frozen, collector disabled")


def apply_realtime(c: RealtimeConfig) -> RtReport:
    """Apply the `realtime.*` settings to the calling thread and report each one."""
    report = RtReport()
    if c.sched_fifo:
        _apply_fifo(report, c.priority)
    else:
        report.add("sched_fifo", True, "off (realtime.sched_fifo: false)")
    if c.mlockall:
        _apply_mlockall(report)
    else:
        report.add("mlockall", True, "off (realtime.mlockall: false)")
    if c.cpu is not None:
        _apply_affinity(report, c.cpu)
    else:
        report.add("cpu_affinity", True, "off (realtime.cpu: null)")
    if c.gc_freeze:
        _apply_gc(report)
    else:
        report.add("gc_freeze", True, "off (realtime.gc_freeze: false)")
    return report


def restore_realtime(report: RtReport) -> None:
    """Undo what `apply_realtime` changed (after the loop, or in tests)."""
    undo = report._undo
    if "sched" in undo:
        policy, prio = undo.pop("sched")
        os.sched_setscheduler(0, policy, os.sched_param(prio))
    if undo.pop("mlock", False):
        _libc.munlockall()
    if "affinity" in undo:
        os.sched_setaffinity(0, undo.pop("affinity"))
    if "gc" in undo:
        gc.unfreeze()
        if undo.pop("gc"):
            gc.enable()


def sleep_until(deadline_ns: int, spin_ns: int) -> int:
    """Sleep to `deadline_ns - spin_ns` on CLOCK_MONOTONIC (absolute), then spin.

    Returns the wake-up time from time.monotonic_ns(), never before the deadline. The
    absolute sleep does not accumulate drift the way relative sleeps do, and the spin
    absorbs the kernel's wake-up latency.
    """
    wake = deadline_ns - spin_ns
    if _clock_nanosleep is not None:
        _deadline.tv_sec, _deadline.tv_nsec = divmod(wake, 1_000_000_000)
        while (
            time.monotonic_ns() < wake
            and _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _deadline_ref, None) == errno.EINTR
        ):
            pass
    else:
        gap = wake - time.monotonic_ns()
        if gap > 0:
            time.sleep(gap / 1e9)
    now = time.monotonic_ns()
    while now < deadline_ns:
        now = time.monotonic_ns()
    return now
