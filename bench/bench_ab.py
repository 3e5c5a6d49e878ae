"""A/B of the lockstep loop against another commit, interleaved in one run.

    .venv/bin/python -m bench.bench_ab REF [--runs 3] [--kinds dtsmnac pid]

These VMs drift by ±20 % within an hour, so a speed-up is only a speed-up when both
versions run side by side: REF is checked out into a temporary git worktree, and the 30 s
default run (lockstep, logging on) alternates between it and this tree, each in its own
process with this venv's interpreter. Prints per version and controller: × real time and
the median cycle (µs) of every run, and their medians.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from controller.factory import CONTROLLERS

ROOT = Path(__file__).resolve().parent.parent

# one default run in the tree it is started in (cwd); prints "x_realtime median_cycle_us"
# The venv's entry points are this tree's: the run registers its own tree's sr800sim plugin
# (from its pyproject.toml), so a tree where the plugin lived elsewhere still runs.
ONE_RUN = """
import pathlib, re, sys, tempfile
sys.path.insert(0, ".")
import can.interfaces
import numpy as np
plugin = re.search(r'sr800sim = "([\\w.]+):(\\w+)"', pathlib.Path("pyproject.toml").read_text())
can.interfaces.BACKENDS["sr800sim"] = plugin.groups()
from bench.bench_cycle import run_cycles
w = run_cycles(sys.argv[1], 30000, True, pathlib.Path(tempfile.mkdtemp()), False)
print(30.0 / w["wall_s"], float(np.median(w["cycle_ns"])) / 1000.0)
"""


def one_run(tree: Path, kind: str) -> tuple[float, float]:
    out = subprocess.run([sys.executable, "-c", ONE_RUN, kind], cwd=tree, capture_output=True,
                         text=True, check=True, timeout=600)
    x, cycle = out.stdout.split()
    return float(x), float(cycle)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", help="the commit to compare with (any git revision)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--kinds", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hil-ab-") as tmp:
        other = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other), args.ref],
                       check=True)
        try:
            trees = {args.ref: other, "this tree": ROOT}
            results: dict[tuple[str, str], list[tuple[float, float]]] = {
                (name, kind): [] for name in trees for kind in args.kinds}
            for _ in range(args.runs):
                for kind in args.kinds:
                    for name, tree in trees.items():
                        results[(name, kind)].append(one_run(tree, kind))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)], check=False)
    for (name, kind), runs in results.items():
        xs, cycles = [x for x, _ in runs], [c for _, c in runs]
        print(f"{name:>12} {kind:8} × real time {' '.join(f'{x:5.2f}' for x in xs)} "
              f"(median {statistics.median(xs):.2f})   cycle µs {' '.join(f'{c:6.1f}' for c in cycles)} "
              f"(median {statistics.median(cycles):.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
