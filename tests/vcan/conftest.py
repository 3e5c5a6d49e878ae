"""The vcan lane: tests against a real SocketCAN vcan0, run by scripts/vcan-lane (`python -m tools.vcan`).

Without vcan0 every test here is skipped, loudly (header and summary say why); the lane's
script fails CI in that case, so a skip can never pass for a green lane.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from tools.vcan.launch import af_can_works

CHANNEL = "vcan0"


def vcan0_missing() -> str | None:
    """Why vcan0 cannot be used here, or None."""
    if not af_can_works():
        return "this kernel has no CAN sockets"
    flags = Path(f"/sys/class/net/{CHANNEL}/flags")
    if not flags.exists():
        return f"{CHANNEL} does not exist"
    if not int(flags.read_text(), 16) & 1:
        return f"{CHANNEL} is down"
    return None


_WHY = vcan0_missing()
_HINT = "run the lane with scripts/vcan-lane (or `python -m tools.vcan -- pytest -m vcan tests/vcan`)"


def pytest_report_header(config: pytest.Config) -> str:
    if _WHY:
        return f"vcan lane: SKIPPED, {_WHY}: {_HINT}"
    return f"vcan lane: {CHANNEL} up ({os.environ.get('HIL_VCAN', 'native')})"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not _WHY:
        return
    skip = pytest.mark.skip(reason=f"VCAN LANE NOT RUN: {_WHY}; {_HINT}")
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    if _WHY and terminalreporter.stats.get("skipped"):
        terminalreporter.write_sep("!", f"VCAN LANE SKIPPED ({_WHY}): {_HINT}", red=True, bold=True)


@pytest.fixture
def open_bus() -> Iterator:
    """Factory for socketcan buses on vcan0 that are shut down after the test."""
    buses: list[can.BusABC] = []

    def make(**kwargs) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=CHANNEL, **kwargs)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()
