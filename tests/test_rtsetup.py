"""hil/runtime/rtsetup.py: the report tells the truth (checked against the kernel), restore works."""

from __future__ import annotations

import errno
import gc
import json
import os
import time

import pytest

from configs.schema import RealtimeConfig
from hil.runtime import rtsetup
from hil.runtime.rtsetup import RESET_ON_FORK, RtReport, apply_realtime, restore_realtime, sleep_until

OFF = {"sched_fifo": False, "priority": 80, "mlockall": False, "cpu": None, "gc_freeze": False,
       "require": False}
NAMES = ["sched_fifo", "mlockall", "cpu_affinity", "gc_freeze"]


@pytest.fixture
def applied():
    """Apply a config, and always undo it: a FIFO pytest on a 2-core VM starves the rest."""
    reports: list[RtReport] = []

    def apply(**settings) -> RtReport:
        reports.append(apply_realtime(RealtimeConfig(**{**OFF, **settings})))
        return reports[-1]

    yield apply
    for report in reports:
        restore_realtime(report)


def vm_locked_kib() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmLck:"))


def test_everything_off_changes_nothing(applied) -> None:
    policy, affinity, enabled = os.sched_getscheduler(0), os.sched_getaffinity(0), gc.isenabled()
    report = applied()
    assert [name for name, _, _ in report.items] == NAMES
    assert report.all_ok
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0), gc.isenabled()) == (policy, affinity, enabled)


def test_report_structure(applied) -> None:
    report = applied(sched_fifo=True, priority=1, mlockall=True, cpu=0, gc_freeze=True)
    assert [name for name, _, _ in report.items] == NAMES
    for name, ok, detail in report.items:
        assert isinstance(name, str) and isinstance(ok, bool) and isinstance(detail, str) and detail
    assert report.all_ok == all(ok for _, ok, _ in report.items)
    d = json.loads(json.dumps(report.as_dict()))
    assert set(d) == set(NAMES) and all(set(v) == {"ok", "detail"} for v in d.values())
    lines = report.format_lines()
    assert len(lines) == 4
    assert all(line.startswith("ok") == ok for line, (_, ok, _) in zip(lines, report.items, strict=True))


def test_sched_fifo_report_matches_kernel_and_restores(applied) -> None:
    before = os.sched_getscheduler(0)
    report = applied(sched_fifo=True, priority=1)
    _, ok, detail = report.items[0]
    is_fifo = os.sched_getscheduler(0) & ~RESET_ON_FORK == os.SCHED_FIFO
    assert ok == is_fifo, detail
    if ok:
        assert os.sched_getparam(0).sched_priority == 1
    restore_realtime(report)
    assert os.sched_getscheduler(0) == before


def test_mlockall_report_matches_vmlck_and_restores(applied) -> None:
    report = applied(mlockall=True)
    _, ok, detail = report.items[1]
    assert ok == (vm_locked_kib() > 0), detail
    restore_realtime(report)
    assert vm_locked_kib() == 0


def test_affinity_pins_and_restores(applied) -> None:
    before = os.sched_getaffinity(0)
    cpu = min(before)
    report = applied(cpu=cpu)
    _, ok, detail = report.items[2]
    assert ok == (os.sched_getaffinity(0) == {cpu}), detail
    restore_realtime(report)
    assert os.sched_getaffinity(0) == before


def test_missing_cpu_fails_and_says_why(applied) -> None:
    report = applied(cpu=4096)
    assert report.items[2][:2] == ("cpu_affinity", False)
    assert "CPU 4096" in report.items[2][2]
    assert not report.all_ok


def test_gc_freeze_disables_and_restores(applied) -> None:
    assert gc.isenabled()
    report = applied(gc_freeze=True)
    assert report.items[3][1] and not gc.isenabled() and gc.get_freeze_count() > 0
    restore_realtime(report)
    assert gc.isenabled() and gc.get_freeze_count() == 0


@pytest.mark.parametrize("priority", [0, 100])
def test_priority_out_of_range_fails(applied, priority: int) -> None:
    report = applied(sched_fifo=True, priority=priority)
    assert report.items[0][:2] == ("sched_fifo", False)
    assert "outside" in report.items[0][2]


def test_eperm_explains_the_fix(applied, monkeypatch) -> None:
    def refuse(*_args) -> None:
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(rtsetup.os, "sched_setscheduler", refuse)
    _, ok, detail = applied(sched_fifo=True, priority=80).items[0]
    assert not ok
    assert detail.startswith("EPERM") and "CAP_SYS_NICE" in detail and "limits.conf" in detail


def test_silently_ignored_request_is_reported_as_failure(applied, monkeypatch) -> None:
    monkeypatch.setattr(rtsetup.os, "sched_setscheduler", lambda *_args: None)
    monkeypatch.setattr(rtsetup.os, "sched_getscheduler", lambda _pid: os.SCHED_OTHER)
    _, ok, detail = applied(sched_fifo=True, priority=80).items[0]
    assert not ok and "SCHED_OTHER" in detail


def test_sleep_until_returns_at_or_after_the_deadline() -> None:
    for spin_ns in (0, 200_000, 5_000_000):
        deadline = time.monotonic_ns() + 2_000_000
        woke = sleep_until(deadline, spin_ns)
        assert deadline <= woke <= time.monotonic_ns()


def test_sleep_until_past_deadline_returns_at_once() -> None:
    deadline = time.monotonic_ns() - 1_000_000
    assert sleep_until(deadline, 200_000) >= deadline
