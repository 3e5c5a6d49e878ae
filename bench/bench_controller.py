"""Per-step cost of the controllers (µs): median and p99.9 over n steps, one process.

    .venv/bin/python bench/bench_controller.py [n] [KEY=VALUE...]   (default n = 100000; --set items)

Inputs follow the default ellipse (from the trajectory), so the nets see realistic values.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from configs import load as load_config
from controller.base import Samples
from controller.factory import CONTROLLERS, make_controller
from controller.trajectory import JointReference


def _measure_one(kind: str, n: int, sets: list[str]) -> dict[str, float]:
    cfg = load_config(None, [f"controller.kind={kind}", *sets])
    ctrl = make_controller(cfg)
    ref = JointReference.of(cfg)
    q, now = np.zeros(2), np.zeros((3, 2))
    qr, qn = now[0], now[1]
    q[:] = cfg.plant.q0_rad
    ctrl.reset(q)
    ref.start(q)
    refs = np.zeros((n, 2, 2))
    for k in range(n):
        ref.fill(k % 30000, now)
        refs[k, 0], refs[k, 1] = qr, qn
    tau = np.zeros(2)
    samples = Samples()
    dt = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(n):
        r = refs[k]
        q[:] = r[0]
        t0 = clock()
        out = ctrl.step(q, r[0], r[1], tau, samples)
        dt[k] = clock() - t0
        tau[:] = out
    us = dt / 1000.0
    return {
        "median_us": float(np.median(us)),
        "p999_us": float(np.percentile(us, 99.9)),
        "max_us": float(us.max()),
    }


def measure(n: int, sets: list[str] | None = None) -> dict:
    """{'dtsmnac': {...}, 'pid': {...}} with median_us, p999_us, max_us of one step."""
    return {kind: _measure_one(kind, n, sets or []) for kind in CONTROLLERS}


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    res = measure(n, sys.argv[2:])
    print(f"{'controller':<10} {'median µs':>10} {'p99.9 µs':>10} {'max µs':>10}   (n = {n})")
    for kind, r in res.items():
        print(f"{kind:<10} {r['median_us']:>10.2f} {r['p999_us']:>10.2f} {r['max_us']:>10.1f}")


if __name__ == "__main__":
    main()
