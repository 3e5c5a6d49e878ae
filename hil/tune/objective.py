"""A trial's score: the mean of the objective metric over its runs (the training scenarios),
a run that did not finish, or has no finite value of the metric, scoring the penalty."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


def run_score(row: dict[str, Any], metric: str, penalty: float) -> float:
    """One run's share of the objective: its metric if it finished (exit 0) with a finite one."""
    value = row.get(metric)
    if row.get("exit_code") != 0 or not isinstance(value, (int, float)) or not math.isfinite(value):
        return penalty
    return float(value)


def score(rows: Iterable[dict[str, Any]], metric: str, penalty: float) -> float:
    values = [run_score(row, metric, penalty) for row in rows]
    return math.fsum(values) / len(values)
