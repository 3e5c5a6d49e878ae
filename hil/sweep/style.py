"""What the study plots (the sweep's and the tune's) share: one fixed colour per controller
kind, so a controller has the same colour in every figure, and log axes labelled in plain
numbers (18, 20, 50 µm, not 1.8×10¹).

The colours are matplotlib's default cycle, fixed per kind (docs/sweep.md): pid C0 (blue),
dtsmnac C1 (orange), pid_ff C2 (green), computed_torque C3 (red); anything else (a kind
added later, a group with no kind) takes C4, C5, ... in the order it first appears.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from matplotlib.axis import Axis
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter, NullLocator

CONTROLLER_COLOURS = {"pid": "C0", "dtsmnac": "C1", "pid_ff": "C2", "computed_torque": "C3"}
MEDIAN_COLOUR = "black"  # the median line on every box: no box face is black


def colours(groups: Iterable[str]) -> dict[str, str]:
    """Each group's colour: a controller kind's own, the others C4, C5, ... in order."""
    out: dict[str, str] = {}
    spare = 4
    for group in groups:
        if group in out:
            continue
        if group in CONTROLLER_COLOURS:
            out[group] = CONTROLLER_COLOURS[group]
        else:
            out[group] = f"C{spare % 10}"
            spare += 1
    return out


def plain(value: float, _pos: object = None) -> str:
    """A tick value as a plain number: 20, 1.5, 0.02, 1e+05 only past 10⁵."""
    return "" if value <= 0 or not math.isfinite(value) else f"{value:.3g}"


def plain_log_ticks(axis: Axis) -> None:
    """Label a log axis in plain numbers, with enough labelled ticks to read it: call it once
    the data are drawn (it looks at the view's span). Within a decade, a few round values
    (18, 19, 20); within about two, also the 2s and 5s of each decade (10, 20, 50, 100);
    wider, the decades alone."""
    lo, hi = sorted(axis.get_view_interval())
    span = math.log10(hi / lo) if lo > 0 and hi > lo else math.inf
    formatter = FuncFormatter(plain)
    if span < 1.0:
        axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
        axis.set_minor_locator(NullLocator())
        axis.set_minor_formatter(NullFormatter())
    elif span < 2.5:
        axis.set_major_locator(LogLocator(base=10.0))
        axis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))
        axis.set_minor_formatter(formatter)
    else:
        axis.set_major_locator(LogLocator(base=10.0))
        axis.set_minor_locator(LogLocator(base=10.0, subs=tuple(range(2, 10))))
        axis.set_minor_formatter(NullFormatter())
    axis.set_major_formatter(formatter)
