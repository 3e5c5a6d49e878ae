"""What a run asks of its logger: `Logger`, the contract the loop, the start-up and the safe
stop are written against, and `LogLost`, what a logger raises when its log is gone.

Three implement it: `hil.log.logger.CycleLogger` (the writer in its own process),
`InlineCycleLogger` (the writer on the loop's thread) and the benchmarks' `NullLogger` (keeps
nothing), so the loop depends on the contract, not on one of them."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from drivers.frames import FrameHook


class LogLost(Exception):
    """The writer died, failed or stalled during the run: the log ends early; the message names
    the cause and says how much of the run the log keeps. `k`: the cycle whose record found it."""

    def __init__(self, message: str, k: int) -> None:
        super().__init__(message)
        self.k = k


class Logger(Protocol):
    """The per-cycle calls are cheap and never block the loop (a lockstep logger may wait for
    room); what does not fit is counted, not raised."""

    frame_sink: FrameHook | None  # what the CANopen master calls per raw frame; None: not logged
    lost: str | None              # why the log ended early and what it keeps; None while it lives

    def record(self, rec: np.ndarray) -> bool:
        """One 0-d CYCLE_DTYPE record; False (counted) if it could not be handed over. May raise
        LogLost (once) when the writer is found gone."""

    def frame(self, t_ns: int, can_id: int, data: bytes, direction: int, flags: int = 0) -> bool:
        """One raw CAN frame; False (counted) if it could not be handed over."""

    def weights(self, k: int, t: float, w: np.ndarray) -> bool:
        """The NN weights of cycle k (the caller decimates); False if not kept."""

    def event(self, t: float, kind: str, detail: str) -> None:
        """A rare event: a state change, a fault, a safe stop."""

    def close(self, summary: dict[str, Any] | None = None) -> dict[str, Any]:
        """Finish the log with `summary`; never raises; a second call returns the first's stats."""

    @property
    def dropped_records(self) -> int: ...

    @property
    def dropped_frames(self) -> int: ...
