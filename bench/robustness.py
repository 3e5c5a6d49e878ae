"""The robustness table: every scenario row × controller as real `hil run`s, written into README.md.

    .venv/bin/python -m bench.robustness                        # 14 rows × 3 controllers, 30 s each
    .venv/bin/python -m bench.robustness --seeds 1 2 3 --check  # fault rows per fault seed, then PASS/FAIL
    .venv/bin/python -m bench.robustness --rows default drop-1 --readme /tmp/R.md --json /tmp/r.json

Each run is `python -m hil.cli run --no-progress --log PATH --set ...`, the command a user
runs (lockstep, the default 30 s unless --duration), on the local cores in parallel; its log
is read back with `hil.offline.summary.inspect_log`, the object `hil inspect LOG --json` prints.
The table goes between the README's robustness markers (nothing else in the file changes),
every run's numbers into the JSON. `--check` then evaluates the acceptance criteria
(`CRITERIA`); the table itself shows what happened, pass or fail.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_cycle import machine  # noqa: E402
from hil.log.mcapio import LogError  # noqa: E402
from hil.offline.summary import inspect_log  # noqa: E402

BEGIN, END = "<!-- robustness:begin -->", "<!-- robustness:end -->"
LAST_LAP = "rms_cartesian_error_last_lap_m"
COMMAND = ".venv/bin/python -m bench.robustness"


@dataclass(frozen=True)
class Row:
    """One scenario: the `--set`s of its runs; `seeded` rows depend on faults.seed (--seeds)."""

    name: str
    label: str
    sets: tuple[str, ...] = ()
    seeded: bool = False


# The encoder noise draws from a stream seeded by faults.seed (drivers/sr800sim/emulator.py), so it is
# seeded too.
ROWS: tuple[Row, ...] = (
    Row("default", "default"),
    Row("noise-0.5", "encoder noise 0.5 counts", ("plant.encoder_noise_counts=0.5",), True),
    Row("noise-1", "encoder noise 1 count", ("plant.encoder_noise_counts=1",), True),
    Row("noise-2", "encoder noise 2 counts", ("plant.encoder_noise_counts=2",), True),
    Row("drop-0.1", "0.1 % frames dropped", ("faults.drop_rate=0.001",), True),
    Row("drop-1", "1 % frames dropped", ("faults.drop_rate=0.01",), True),
    Row("drop-2", "2 % frames dropped", ("faults.drop_rate=0.02",), True),
    Row("glitch-0.1", "0.1 % encoder glitches", ("faults.encoder_glitch_rate=0.001",), True),
    Row("glitch-0.5", "0.5 % encoder glitches", ("faults.encoder_glitch_rate=0.005",), True),
    Row("coulomb-2.5", "Coulomb friction × 2.5", ("plant.scale.coulomb=2.5",)),
    Row("sine-0.137", "8 N·m sine on joint 1 at 0.137 Hz (not lap-periodic)",
        ("plant.disturbance=[{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8, "
         "freq_hz: 0.137}]",)),
    Row("step-j2", "5 N·m step on joint 2 at 15 s",
        ("plant.disturbance=[{joint: 2, kind: pulse, start_s: 15, duration_s: 1000, amplitude_nm: 5}]",)),
    Row("payload-5", "payload 1 → 5 kg picked up at 12 s",
        ("plant.payload_change=[{at_s: 12, payload_kg: 5}]",)),
    Row("period-2.5", "fast laps: 2.5 s period", ("trajectory.period_s=2.5",)),
    Row("heavy", "heavy: 3 kg payload, viscous × 1.3", ("plant.payload_kg=3", "plant.scale.viscous=1.3")),
    Row("eight", "figure-eight path", ("trajectory.kind=eight",)),
    Row("sine-0.1", "8 N·m sine on joint 1 at 0.1 Hz (lap-periodic)",
        ("plant.disturbance=[{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8, "
         "freq_hz: 0.1}]",)),
)
ROW_BY_NAME = {r.name: r for r in ROWS}


@dataclass(frozen=True)
class Controller:
    """A column group: the `hil run` flags that choose the controller."""

    key: str
    label: str
    args: tuple[str, ...]


CONTROLLERS: tuple[Controller, ...] = (
    Controller("pid", "PID", ("--controller", "pid")),
    Controller("dtsmnac", "DTSMNAC", ("--controller", "dtsmnac")),
    Controller("frozen", "DTSMNAC, frozen weights",
               ("--controller", "dtsmnac", "--set", "controller.dtsmnac={adapt: false}")),
)


@dataclass(frozen=True)
class Run:
    """One `hil run` of the table."""

    row: Row
    controller: Controller
    seed: int | None  # faults.seed set on the command line; None: the config's (unseeded rows)

    @property
    def name(self) -> str:
        return f"{self.row.name}-{self.controller.key}" + ("" if self.seed is None else f"-seed{self.seed}")


def plan(rows: Iterable[Row], seeds: list[int]) -> list[Run]:
    """Every row × controller; the seeded rows once per seed."""
    return [Run(row, c, seed)
            for row in rows for seed in (seeds if row.seeded else [None]) for c in CONTROLLERS]


def run_sets(run: Run) -> list[str]:
    """The row's `--set`s, plus faults.seed for a seeded row."""
    return [*run.row.sets, *([] if run.seed is None else [f"faults.seed={run.seed}"])]


def hil_args(run: Run, log: Path, duration: float | None) -> list[str]:
    """`hil run` as a user types it, through this interpreter."""
    args = [sys.executable, "-m", "hil.cli", "run", "--no-progress", "--log", str(log), *run.controller.args]
    for kv in run_sets(run):
        args += ["--set", kv]
    if duration is not None:
        args += ["--duration", repr(duration)]
    return args


def exit_of(code: int, events: list[dict[str, Any]]) -> str:
    """`done`, or the trip a safe stop names (the run logs the trip's event just before it)."""
    if code == 0:
        return "done"
    kinds = [e["kind"] for e in events]
    if "safe_stop" in kinds and kinds.index("safe_stop") > 0:
        return kinds[kinds.index("safe_stop") - 1]
    return f"exit {code}"


def execute(run: Run, logs: Path, duration: float | None) -> dict[str, Any]:
    """One `hil run` and its log read back: a JSON-able result (log file name, no paths)."""
    log = logs / f"{run.name}.mcap"
    args = hil_args(run, log, duration)
    t0 = time.perf_counter()
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
    res: dict[str, Any] = {
        "row": run.row.name, "controller": run.controller.key, "seed": run.seed,
        "args": ["hil", *args[3:]], "exit_code": proc.returncode, "wall_s": time.perf_counter() - t0,
    }
    res["args"][res["args"].index(str(log))] = log.name
    try:
        res["inspect"] = inspect_log(log)
    except LogError as err:
        res["inspect"] = None
        res["error"] = f"{err}; stderr: {proc.stderr.strip()[-500:]}"
    else:
        del res["inspect"]["path"]
    res["exit"] = exit_of(proc.returncode, res["inspect"]["events"] if res["inspect"] else [])
    return res


def run_all(runs: list[Run], logs: Path, duration: float | None, workers: int) -> list[dict[str, Any]]:
    """Every run, `workers` at a time; results in plan order, progress on stderr."""
    out: dict[int, dict[str, Any]] = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(execute, run, logs, duration): i for i, run in enumerate(runs)}
        for n, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            out[i] = r = fut.result()
            print(f"[robustness] {n}/{len(runs)} {runs[i].name}: {r['exit']}, last lap "
                  f"{um(metric(r, LAST_LAP))} µm ({r['wall_s']:.1f} s)",
                  file=sys.stderr, flush=True)
    return [out[i] for i in range(len(runs))]


# ---------------------------------------------------------------------------------------------
# numbers per run, worst over seeds, the Markdown


def metric(res: dict[str, Any], key: str) -> float | None:
    """A scalar of the run's inspect object; for a per-joint metric the larger joint; None if unknown."""
    v = (res.get("inspect") or {}).get(key)
    if isinstance(v, list):
        return None if not v or None in v else max(v)
    return v


def worst(results: list[dict[str, Any]], key: str) -> float | None:
    """The largest over runs (seeds); unknown if any run's is."""
    vals = [metric(r, key) for r in results]
    return None if not vals or None in vals else max(vals)


def exits(results: list[dict[str, Any]]) -> str:
    """`done`, or every other outcome with the seed it happened at."""
    bad = [r["exit"] + ("" if r["seed"] is None or len(results) == 1 else f" (seed {r['seed']})")
           for r in results if r["exit"] != "done"]
    return ", ".join(bad) if bad else "done"


def um(x: float | None, nd: int = 2) -> str:
    return "n/a" if x is None else f"{x * 1e6:.{nd}f}"


def pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 100:.2f} %"


def markdown(results: list[dict[str, Any]], header: str, json_name: str) -> str:
    """The table block: the line that says who wrote it, the table, its caption."""
    names = list(dict.fromkeys(r["row"] for r in results))
    seeds = sorted({r["seed"] for r in results if r["seed"] is not None})
    cols = "".join(f" {c.label}: last lap / max µm | exit | at clamp |" for c in CONTROLLERS)
    lines = [header, "", "| scenario (`--set`) |" + cols, "|---|" + "---:|---|---:|" * len(CONTROLLERS)]
    for name in names:
        row = ROW_BY_NAME[name]
        label = (row.label + ": " + ", ".join(f"`{s}`" for s in row.sets)) if row.sets else row.label
        if row.seeded and len(seeds) > 1:
            label += " †"
        cells = []
        for c in CONTROLLERS:
            rs = [r for r in results if r["row"] == name and r["controller"] == c.key]
            cells.append(f" {um(worst(rs, LAST_LAP))} / "
                         f"{um(worst(rs, 'max_cartesian_error_m'), 1)} | {exits(rs)} | "
                         f"{pct(worst(rs, 'torque_at_clamp_share'))} |")
        lines.append(f"| {label} |" + "".join(cells))
    caption = (
        "Cartesian tracking error of the last full lap (RMS) and of the whole run after the approach (max); "
        "exit: `done`, or the trip that ended the run in a safe stop; at clamp: the share of tracking cycles "
        "with the torque sent at `safety.torque_limit_nm` (the larger of the two joints). Frozen weights: "
        "`--set 'controller.dtsmnac={adapt: false}'`."
    )
    if len(seeds) > 1:
        caption += (f" † run with `faults.seed` = {', '.join(map(str, seeds))} (the encoder noise draws "
                    "from it too): the worst over the seeds.")
    caption += f" Every run's numbers: `{json_name}`."
    return "\n".join([*lines, "", caption])


def replace_block(text: str, block: str) -> str:
    """`text` with what is between the robustness markers replaced by `block`; the rest unchanged."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"expected one {BEGIN} … {END} pair")
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[:a] + "\n" + block.strip("\n") + "\n" + text[b:]


# ---------------------------------------------------------------------------------------------
# acceptance criteria (--check)

CLAMP_SHARE_MAX = 0.01
# DTSMNAC's last-lap RMS bound, m, on the rows with little noise / few drops, and on the harder ones.
NOISE_DROP_LIMITS_M = {"noise-0.5": 50e-6, "noise-1": 50e-6, "drop-0.1": 50e-6, "drop-1": 50e-6,
                       "noise-2": 100e-6, "drop-2": 100e-6}
DEFAULT_LIMIT_M = 4.0e-6
ADAPT_OVER_FROZEN_MAX = 1.05

Cases = list[tuple[str, bool]]  # (what was compared, whether it passed)


def _pairs(results: list[dict[str, Any]]) -> dict[tuple[str, int | None], dict[str, dict[str, Any]]]:
    """The runs of each (row, seed) by controller: the same scenario, the same noise."""
    out: dict[tuple[str, int | None], dict[str, dict[str, Any]]] = {}
    for r in results:
        out.setdefault((r["row"], r["seed"]), {})[r["controller"]] = r
    return out


def _where(row: str, seed: int | None) -> str:
    return row + ("" if seed is None else f" seed {seed}")


def _le(a: float | None, b: float) -> bool:
    return a is not None and a <= b


def _done_unclamped(results: list[dict[str, Any]]) -> Cases:
    out = []
    for r in results:
        share = metric(r, "torque_at_clamp_share")
        ok = r["exit"] == "done" and share is not None and share < CLAMP_SHARE_MAX
        out.append((f"{_where(r['row'], r['seed'])} {r['controller']}: {r['exit']}, at clamp {pct(share)}",
                    ok))
    return out


def _ratio_cases(results: list[dict[str, Any]], a: str, b: str, factor: float) -> Cases:
    """Controller a's last-lap RMS against factor × b's, per (row, seed) that ran both."""
    out = []
    for (row, seed), by in _pairs(results).items():
        if a in by and b in by:
            x, y = metric(by[a], LAST_LAP), metric(by[b], LAST_LAP)
            out.append((f"{_where(row, seed)}: {a} {um(x)} µm, {b} {um(y)} µm",
                        y is not None and _le(x, factor * y)))
    return out


def _limit_cases(results: list[dict[str, Any]], limits: dict[str, float]) -> Cases:
    return [(f"{_where(r['row'], r['seed'])}: {um(metric(r, LAST_LAP))} µm "
             f"(≤ {limits[r['row']] * 1e6:g})",
             _le(metric(r, LAST_LAP), limits[r["row"]]))
            for r in results if r["controller"] == "dtsmnac" and r["row"] in limits]


CRITERIA: tuple[tuple[str, Callable[[list[dict[str, Any]]], Cases]], ...] = (
    (f"every run exits done, with the torque at the clamp on < {CLAMP_SHARE_MAX * 100:g} % of cycles",
     _done_unclamped),
    ("DTSMNAC's last-lap RMS ≤ PID's on every row", lambda rs: _ratio_cases(rs, "dtsmnac", "pid", 1.0)),
    ("DTSMNAC's last-lap RMS ≤ 50 µm at noise ≤ 1 count and drops ≤ 1 %, ≤ 100 µm at 2 counts and 2 %",
     lambda rs: _limit_cases(rs, NOISE_DROP_LIMITS_M)),
    (f"DTSMNAC's last-lap RMS on the clean default ≤ {DEFAULT_LIMIT_M * 1e6:g} µm",
     lambda rs: _limit_cases(rs, {"default": DEFAULT_LIMIT_M})),
    (f"DTSMNAC (adaptive) no more than {(ADAPT_OVER_FROZEN_MAX - 1) * 100:g} % worse than frozen weights "
     "on any row",
     lambda rs: _ratio_cases(rs, "dtsmnac", "frozen", ADAPT_OVER_FROZEN_MAX)),
)


def check(results: list[dict[str, Any]]) -> list[tuple[str, str, list[str]]]:
    """(criterion, PASS | FAIL | SKIP, the failing cases) per criterion; SKIP when no run applies."""
    out = []
    for name, cases_of in CRITERIA:
        cases = cases_of(results)
        failed = [what for what, ok in cases if not ok]
        out.append((name, "SKIP" if not cases else ("FAIL" if failed else "PASS"), failed))
    return out


# ---------------------------------------------------------------------------------------------


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces the numbers (not where they were written or how fast)."""
    parts = [COMMAND]
    if set(args.rows) != set(ROW_BY_NAME):
        parts += ["--rows", *(r.name for r in ROWS if r.name in args.rows)]
    if args.seeds != [1]:
        parts += ["--seeds", *map(str, args.seeds)]
    if args.duration is not None:
        parts += ["--duration", f"{args.duration:g}"]
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", nargs="+", default=[r.name for r in ROWS], choices=list(ROW_BY_NAME),
                    metavar="NAME", help=f"a subset of the rows: {' '.join(ROW_BY_NAME)}")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1], help="faults.seed values for the fault rows")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--duration", type=float, help="seconds of robot time per run (default: the config's)")
    ap.add_argument("--logs", metavar="DIR", help="keep the logs here (default: a temporary directory)")
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--json", default=str(ROOT / "bench" / "robustness.json"))
    ap.add_argument("--check", action="store_true", help="then print PASS/FAIL per acceptance criterion")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be at least 1")
    readme, json_path = Path(args.readme), Path(args.json)
    text = readme.read_text()
    try:
        replace_block(text, "")  # no markers: fail now, not after the runs
    except ValueError as err:
        ap.error(f"--readme {readme}: {err}")
    runs = plan([r for r in ROWS if r.name in args.rows], args.seeds)
    started = dt.datetime.now().astimezone()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hil-robustness-") as tmp:
        logs = Path(args.logs or tmp).resolve()  # `hil run` runs in the repository root
        logs.mkdir(parents=True, exist_ok=True)
        results = run_all(runs, logs, args.duration, args.workers)
    wall = time.perf_counter() - t0
    info = machine()
    header = (f"Written by `{command_line(args)}` on {started:%Y-%m-%d} at commit {info['git']}; "
              f"{len(runs)} runs in {wall / 60:.1f} min on {args.workers} workers.")
    json_name = os.path.relpath(json_path.resolve(), readme.resolve().parent)
    readme.write_text(replace_block(text, markdown(results, header, json_name)))
    json_path.write_text(json.dumps({
        "command": command_line(args), "started": started.isoformat(timespec="seconds"), "wall_s": wall,
        "workers": args.workers, "duration_s": args.duration, "seeds": args.seeds, "machine": info,
        "runs": results}, indent=1))
    print(f"wrote {readme} and {json_path}: {len(runs)} runs, wall time {wall:.0f} s "
          f"on {args.workers} workers")
    if not args.check:
        return 0
    verdicts = check(results)
    for name, status, failed in verdicts:
        print(f"{status}  {name}")
        for what in failed:
            print(f"        {what}")
    return 1 if any(status == "FAIL" for _, status, _ in verdicts) else 0


if __name__ == "__main__":
    sys.exit(main())
