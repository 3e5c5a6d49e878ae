"""A/B of the lockstep loop against another commit, interleaved in one run.

    .venv/bin/python -m bench.bench_ab REF [--runs 3] [--kinds dtsmnac pid] [--commands 30 2] [--sweep 48]

These VMs drift by ±20 % within an hour, so a speed-up is only a speed-up when both
versions run side by side: REF is checked out into a temporary git worktree, and the 30 s
default run (lockstep, logging on) alternates between it and this tree, each in its own
process with this venv's interpreter. Prints per version and controller: × real time and
the median cycle (µs) of every run, and their medians. Then the whole `hil run` command
of the default run (DTSMNAC, lockstep, logging) for each of `--commands` seconds, timed
from process start to exit, alternating likewise: wall s, × real time, and the CPU s it
and its writer used (less sensitive than wall time to a machine busy with other work).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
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


def one_command(tree: Path, seconds: float, tmp: Path) -> tuple[float, float]:
    """(wall s, CPU s of the process and its children) of one default `hil run` in `tree`."""
    log = tmp / f"cmd-{os.getpid()}.mcap"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # `python -m hil` starts where the `hil` console script does (hil/entry.py)
    entry = "hil" if (tree / "hil" / "__main__.py").is_file() else "hil.cli"
    subprocess.run([sys.executable, "-m", entry, "run", "--no-progress", "--duration", str(seconds),
                    "--log", str(log)], cwd=tree, capture_output=True, check=True, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    log.unlink(missing_ok=True)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def one_sweep(tree: Path, points: int, tmp: Path) -> tuple[float, float]:
    """(wall s, CPU s of it and its workers) of `hil sweep` of `points` default runs in `tree`."""
    spec, out = tmp / "sweep.yaml", tmp / f"sweep-{time.monotonic_ns()}"
    spec.write_text(f"base: {{loop.duration_s: 30}}\nseeds: {points}\n")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    entry = "hil" if (tree / "hil" / "__main__.py").is_file() else "hil.cli"
    subprocess.run([sys.executable, "-m", entry, "sweep", str(spec), "--out", str(out), "--workers", "2",
                    "--no-progress"], cwd=tree, capture_output=True, check=True, timeout=3600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", help="the commit to compare with (any git revision)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--kinds", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    ap.add_argument("--commands", nargs="*", type=float, default=[30.0, 2.0], metavar="SECONDS",
                    help="durations of the whole-command runs (none: skip them)")
    ap.add_argument("--sweep", type=int, default=0, metavar="POINTS",
                    help="also time `hil sweep` of this many default runs on 2 workers (0: skip)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hil-ab-") as tmp:
        other = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other), args.ref],
                       check=True)
        try:
            for tree in (other, ROOT):  # each tree as scripts/setup leaves it: kernels ahead of time
                if (tree / "numeric" / "aot.py").is_file():
                    subprocess.run([sys.executable, "-m", "numeric.aot"], cwd=tree, check=True,
                                   capture_output=True, timeout=900)
            trees = {args.ref: other, "this tree": ROOT}
            results: dict[tuple[str, str], list[tuple[float, float]]] = {
                (name, kind): [] for name in trees for kind in args.kinds}
            for _ in range(args.runs):
                for kind in args.kinds:
                    for name, tree in trees.items():
                        results[(name, kind)].append(one_run(tree, kind))
            commands: dict[tuple[str, float], list[tuple[float, float]]] = {
                (name, d): [] for d in args.commands for name in trees}
            for _ in range(args.runs):
                for d in args.commands:
                    for name, tree in trees.items():
                        commands[(name, d)].append(one_command(tree, d, Path(tmp)))
            sweeps: dict[str, list[tuple[float, float]]] = {name: [] for name in trees}
            for _ in range(args.runs if args.sweep else 0):
                for name, tree in trees.items():
                    sweeps[name].append(one_sweep(tree, args.sweep, Path(tmp)))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)], check=False)
    for (name, kind), runs in results.items():
        xs, cycles = [x for x, _ in runs], [c for _, c in runs]
        print(f"{name:>12} {kind:8} × real time {' '.join(f'{x:5.2f}' for x in xs)} "
              f"(median {statistics.median(xs):.2f})   cycle µs {' '.join(f'{c:6.1f}' for c in cycles)} "
              f"(median {statistics.median(cycles):.1f})")
    for (name, d), runs in commands.items():
        walls, cpus = [w for w, _ in runs], [c for _, c in runs]
        wall = statistics.median(walls)
        print(f"{name:>12} hil run {d:g} s: wall s {' '.join(f'{w:5.2f}' for w in walls)} "
              f"(median {wall:.2f}, "
              f"{d / wall:.1f}× real time)   CPU s {' '.join(f'{c:5.2f}' for c in cpus)} "
              f"(median {statistics.median(cpus):.2f})")
    for name, runs in sweeps.items():
        if runs:
            rates, cpus = [args.sweep * 3600.0 / w for w, _ in runs], [c for _, c in runs]
            print(f"{name:>12} hil sweep {args.sweep} points: points per hour "
                  f"{' '.join(f'{r:6.0f}' for r in rates)} (median {statistics.median(rates):.0f})   CPU s "
                  f"{' '.join(f'{c:6.1f}' for c in cpus)} (median {statistics.median(cpus):.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
