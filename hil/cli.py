"""The `hil` command line (docs/design.md §8). Bad input exits 2 with one line, never a traceback.

One function adds each command's arguments (`_args_run`, ...) and one runs it (`cmd_run`, ...);
`COMMANDS` lists them in the order `hil --help` shows. A new command is two functions and a row.

Importing this module imports only the standard library: `hil --version` and `hil --help`
import nothing else, a command's arguments are added only for that command (their help shows
configs/default.yaml's values), and each command imports what it runs when it runs
(BENCHMARKS.md, "Start-up"). A command whose optional part is not installed says which extra
brings it (hil/extras.py).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.extras import MissingExtra, extra_of, require

EXIT_PARTIAL = 1  # an offline command's result is partial: the log was damaged or foreign in part
EXIT_BAD_INPUT = 2
EXIT_SIGINT = 128 + signal.SIGINT
EXIT_SIGPIPE = 128 + signal.SIGPIPE  # what a Unix tool's shell status is when its reader went away
OFFLINE = {"inspect", "plot", "compare", "replay", "export", "recover"}
REPO_ROOT = Path(__file__).resolve().parents[1]
VCAN_LAUNCHER = REPO_ROOT / "tools" / "vcan" / "launch.py"  # in a clone only: tools/ is not shipped


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line and exits 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


class BadInput(Exception):
    """Any user mistake that should end in one line and exit 2."""


def _default(key: str) -> Any:
    """A key's value in configs/default.yaml, for the help text (shown, never copied)."""
    import configs

    return configs.get_dotted(configs.defaults(), key)


def _uml_profile() -> Path:
    """configs/vcan-uml.yaml: the wall-clock supervision inside User-Mode Linux."""
    import configs

    return configs.DEFAULT_PATH.parent / "vcan-uml.yaml"


def _version() -> str:
    """The installed version (pyproject.toml takes it from hil.__version__): read without
    importlib.metadata, whose import alone costs more than the rest of `hil --version`."""
    from hil import __version__

    return __version__


# --- each command's arguments --------------------------------------------------------------

def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML profile laid over configs/default.yaml")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable, later wins), e.g. plant.payload_kg=2.0")


def _bus_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="INTERFACE:CHANNEL",
                   help="any python-can bus, e.g. socketcan:vcan0 (bus.interface:bus.channel; default "
                        f"{_default('bus.interface')}:{_default('bus.channel')}, the embedded emulator)")


def _json_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--json", action="store_true", help=f"print {what} as JSON (default: a table for humans)")


def _args_run(p: argparse.ArgumentParser) -> None:
    from configs import CONTROLLERS

    _config_args(p)
    p.add_argument("--controller", choices=list(CONTROLLERS),
                   help=f"controller.kind (default {_default('controller.kind')})")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help=f"control time in robot seconds, the approach included "
                        f"(loop.duration_s; default {_default('loop.duration_s')})")
    p.add_argument("--pacing", choices=["lockstep", "realtime"],
                   help=f"lockstep: as fast as the bus answers, reproducible; realtime: a SYNC every period "
                        f"(loop.pacing; default {_default('loop.pacing')})")
    _bus_arg(p)
    p.add_argument("--log", metavar="PATH",
                   help=f"the MCAP log to write (log.path; default {_default('log.dir')}/<time>-<controller>"
                        ".mcap; missing folders are made only under the current directory)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the log if it exists (log.overwrite; default: an existing log is refused)")
    p.add_argument("--require-rt", action="store_true",
                   help="refuse to start without full real-time setup (realtime.require)")
    p.add_argument("--torque-off", action="store_true",
                   help="read encoders, command zero torque (wiring, direction and scaling check)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar on stderr (it is off anyway when stderr is not a terminal)")
    p.add_argument("--live", metavar="[HOST:]PORT",
                   help="serve the run over the Foxglove WebSocket protocol (host 127.0.0.1 unless given; "
                        "default: off)")


def _args_config(p: argparse.ArgumentParser) -> None:
    _config_args(p)


def _args_emulate(p: argparse.ArgumentParser) -> None:
    _config_args(p)
    _bus_arg(p)


def _args_inspect(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="one or more MCAP logs")
    _json_arg(p, "one object for one log, a list of them for several")


def _args_plot(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG")
    p.add_argument("--out", metavar="DIR", help="folder for the PNGs (default: LOG without .mcap)")


def _args_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="two or more MCAP logs; ratios are to the first (A)")
    _json_arg(p, "every log's metrics and their ratios to A")
    p.add_argument("--out", metavar="DIR", help="also write overlaid plots here (default: none)")


def _args_identify(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="logs to fit (an excitation run: trajectory.kind: excitation)")
    p.add_argument("--out", metavar="PROFILE.yaml", required=True,
                   help="write the identified model section here")
    p.add_argument("--validate", metavar="LOG",
                   help="predict the torque of this run (not fitted on), with a plot")
    p.add_argument("--plot", metavar="PNG", help="the validation plot (default: PROFILE-validation.png)")
    p.add_argument("--cutoff-hz", type=float, default=10.0,
                   help="zero-phase smoothing cutoff (default: 10 Hz)")
    _json_arg(p, "the parameters, their standard deviations, the residual and the validation")


def _args_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG")
    _json_arg(p, "the result")


def _args_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG")
    p.add_argument("--format", required=True, choices=["candump", "csv"],
                   help="candump: every raw frame (candump -L); csv: one row per cycle record")
    p.add_argument("--out", metavar="PATH", help="the file to write (default: LOG with .log or .csv)")
    p.add_argument("--absolute-time", action="store_true",
                   help="candump: epoch times (default: the log's monotonic clock, as canplayer takes it)")


def _args_recover(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG")
    p.add_argument("--out", metavar="PATH", help="the complete copy (default: LOG-recovered.mcap)")
    _json_arg(p, "what was copied and what was passed over")


def _args_view(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG")
    p.add_argument("--port", type=int, default=8765, metavar="PORT",
                   help="on 127.0.0.1 (0: any free port; default 8765)")


def _args_doctor(p: argparse.ArgumentParser) -> None:
    _config_args(p)
    _bus_arg(p)
    p.add_argument("--eds", metavar="FILE",
                   help="check a drive's EDS/DCF for what the bridge needs, instead of this machine and bus")


def _args_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.yaml")
    p.add_argument("--out", required=True, metavar="DIR", help="results, journal and figures (resumable)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler instead (default: local workers)")
    p.add_argument("--keep-logs", action="store_true", help="keep each run's MCAP log in DIR/logs/")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")


def _args_tune(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.yaml", help="controllers, spaces, scenarios (studies/tune.yaml)")
    p.add_argument("--out", required=True, metavar="DIR", help="best.yaml, heldout.csv, summary.md, "
                   "every run's row and the journal (resumable)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler instead (default: local workers)")
    p.add_argument("--trials", type=int, metavar="N", help="trials per controller (default: the spec's)")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")


def _args_vcan(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--auto", dest="mode", action="store_const", const="auto",
                   help="natively if this kernel can, else in User-Mode Linux (the default)")
    g.add_argument("--native", dest="mode", action="store_const", const="native",
                   help="this kernel only (vcan0 exists or, as root, can be made)")
    g.add_argument("--uml", dest="mode", action="store_const", const="uml",
                   help="always inside User-Mode Linux (hil run / emulate there widen their wall-clock "
                        "supervision by configs/vcan-uml.yaml)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="seconds CMD may run (default %(default)g)")
    p.add_argument("--mem", default="1G", help="UML's memory (default %(default)s)")
    p.add_argument("cmd", nargs=argparse.REMAINDER, metavar="-- CMD ...", help="the command to run")
    p.set_defaults(mode="auto")


# --- the commands --------------------------------------------------------------------------

def _uml_sets() -> list[str]:
    """configs/vcan-uml.yaml as --set items (laid under the user's own)."""
    import configs

    profile = _uml_profile()
    data = configs.read_yaml(profile.read_bytes(), str(profile))

    def flat(d: dict, prefix: str) -> list[str]:
        out = []
        for k, v in d.items():
            out += flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}={json.dumps(v)}"]
        return out

    return flat(data, "")


def _load(args: argparse.Namespace, extra: list[str]) -> tuple[Any, str]:
    """The effective config and its text (the header says where every value came from). Inside
    User-Mode Linux (HIL_VCAN=uml, set by `hil vcan`) on a real bus the UML profile's keys come
    before the user's --set items."""
    from configs import load as load_config
    from configs import to_dict, yaml12

    sets = list(args.sets) + extra
    config = load_config(args.config, sets)
    if os.environ.get("HIL_VCAN") == "uml" and config.bus.interface != "sr800sim":
        uml = _uml_sets()
        print(f"hil {args.command}: inside User-Mode Linux (HIL_VCAN=uml): wall-clock supervision widened by "
              f"{_uml_profile().name}: {' '.join('--set ' + s for s in uml)} (your --set items still win)",
              file=sys.stderr)
        sets = uml + sets
        config = load_config(args.config, sets)
    header = [f"# effective configuration; profile: {args.config or 'configs/default.yaml'}"]
    header += [f"# --set {s}" for s in sets]
    return config, "\n".join(header) + "\n" + yaml12.dump(to_dict(config))


def _bus_sets(spec: str | None) -> list[str]:
    if spec is None:
        return []
    interface, _, channel = spec.partition(":")
    if not interface:
        raise BadInput(f"--bus {spec!r}: expected INTERFACE:CHANNEL, e.g. socketcan:vcan0")
    if not channel and re.fullmatch(r"(v|vx|sl)?can\d+", interface):  # a SocketCAN device's name
        raise BadInput(f"--bus {spec!r}: {interface} is a channel, not a python-can interface: "
                       f"expected INTERFACE:CHANNEL, e.g. --bus socketcan:{interface}")
    sets = [f"bus.interface={interface}"]
    if channel:
        sets.append(f"bus.channel={channel}")
    return sets


def _live_sets(spec: str | None) -> list[str]:
    """--live [HOST:]PORT as live.host / live.port (the host only if given: 127.0.0.1 otherwise)."""
    if spec is None:
        return []
    host, _, port = spec.rpartition(":")
    if not (port.isascii() and port.isdigit()) or (":" in spec and not host):
        raise BadInput(f"--live {spec!r}: expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765")
    if int(port) > 65535:
        raise BadInput(f"--live {spec!r}: port {int(port)} is out of range (1-65535, or 0 for any free port)")
    return [f"live.port={int(port)}"] + ([f"live.host={json.dumps(host.strip('[]'))}"] if host else [])


def _run_sets(args: argparse.Namespace) -> list[str]:
    """`hil run`'s shorthand flags as the config keys they stand for."""
    extra = _bus_sets(args.bus) + _live_sets(args.live)
    if args.controller:
        extra.append(f"controller.kind={args.controller}")
    if args.duration is not None:
        extra.append(f"loop.duration_s={args.duration!r}")
    if args.pacing:
        extra.append(f"loop.pacing={args.pacing}")
    if args.log:
        extra.append(f"log.path={json.dumps(args.log)}")
    if args.overwrite:
        extra.append("log.overwrite=true")
    if args.require_rt:
        extra.append("realtime.require=true")
    if args.no_progress or not sys.stderr.isatty():
        extra.append("loop.progress=false")
    return extra


def check_log_folder(path: Path) -> None:
    """A log's missing folders are made only under the current directory: a typo such as
    `--log /nonexistent-dir/x.mcap` is named, not made at the root. A folder this user cannot
    look into is left to the run, which names it in one line when it makes the log (after a
    `--require-rt` refusal, which touches no file)."""
    folder = path.parent
    try:
        if folder.is_dir():
            return
        missing = folder
        while not missing.parent.exists() and missing.parent != missing:
            missing = missing.parent
        if missing.exists():
            raise BadInput(f"log {path}: {missing} is not a folder")
    except PermissionError:
        return
    if path.is_absolute() or ".." in path.parts:
        try:
            folder.resolve().relative_to(Path.cwd().resolve())
        except ValueError:
            raise BadInput(f"log {path}: folder {missing} does not exist (hil run makes missing folders "
                           "only under the current directory)") from None


def cmd_run(args: argparse.Namespace) -> int:
    """A run handles SIGINT/SIGTERM itself from its first step to its closed log; a SIGINT
    before (while the code loads) means nothing was run, one after cuts the summary short:
    each one line, never a traceback."""
    try:
        config, text = _load(args, _run_sets(args))
        if config.live.port is not None:
            require("run --live", "live")
        loading = config.loop.progress and sys.stderr.isatty()
        if loading:  # the first run on a machine compiles the loop's arithmetic for seconds
            sys.stderr.write("hil run: loading (the first run on a machine compiles the loop, ~5 s) …")
            sys.stderr.flush()
        from hil.runtime.run import log_path, run

        if loading:
            sys.stderr.write("\r" + " " * 80 + "\r")
        check_log_folder(log_path(config))
        if config.trajectory.kind == "excitation":
            from configs import ConfigError
            from numeric.excitation import checked

            try:
                excitation = checked(config.trajectory.excitation, config.trajectory.period_s)
                print(excitation.describe(), file=sys.stderr)
            except ValueError as err:
                raise ConfigError(str(err)) from None
    except KeyboardInterrupt:
        print("\nhil run: interrupted (SIGINT) before the run started; nothing was run", file=sys.stderr)
        return EXIT_SIGINT
    summary = run(config, text, sys.argv, torque_off=args.torque_off)
    if summary["log"] is not None:
        try:
            _print_run_summary(Path(summary["log"]), summary)
        except KeyboardInterrupt:
            print(f"log: {summary['log']} (summary cut short by SIGINT)")
    return summary["exit_code"]


def _print_run_summary(path: Path, summary: dict) -> None:
    """The log's inspect table (its first row names the log), or the run's own summary."""
    from hil.offline.summary import format_inspect, inspect_log

    try:
        print(format_inspect(inspect_log(path)))
    except Exception as err:  # the run's outcome is already decided; say what failed to read
        print(f"(could not summarise {path}: {err})", file=sys.stderr)
        print(to_json(summary))
    if summary["exit_code"]:
        print(f"stopped: {summary['exit_reason']}", file=sys.stderr)


def _raise_interrupt(signum: int, _frame) -> None:
    raise KeyboardInterrupt(signum)


def _run_study(args: argparse.Namespace, missing: str, work: Callable[[Any], Any],
               tally: Callable[[Any], str]) -> int:
    """`hil sweep` and `hil tune`: the executor from --workers / --scheduler, `work(executor)`,
    then its summary, `tally(result)` and its files. Both resume, so an executor failure or a
    signal (as in hil run, also where a shell left SIGINT ignored) says to run it again for the
    `missing` rest."""
    require(args.command, "study", *(["cluster"] if args.scheduler else []))
    from hil.sweep.engine import WORKER_STDERR
    from hil.sweep.executor import ExecutorError
    from hil.sweep.executors import make_executor
    from hil.sweep.journal import JournalError

    if args.workers is not None and (args.workers < 1 or args.scheduler):
        raise BadInput("--workers: expected N >= 1, and not with --scheduler (the cluster has its own)")
    try:
        executor = make_executor(args.workers, args.scheduler, Path(args.out) / WORKER_STDERR)
    except ExecutorError as err:
        raise BadInput(str(err)) from None
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_interrupt)
    try:
        result = work(executor)
    except JournalError as err:
        raise BadInput(str(err)) from None
    except ExecutorError as err:
        print(f"hil {args.command}: {err}; run it again to finish the missing {missing}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as stop:
        print(f"hil {args.command}: interrupted; run it again to finish the missing {missing}",
              file=sys.stderr)
        return 128 + (stop.args[0] if stop.args else signal.SIGINT)
    print(result.summary, end="")
    print(tally(result), file=sys.stderr)
    for path in result.files:
        print(path)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    require("sweep", "study", *(["cluster"] if args.scheduler else []))
    from hil.sweep.engine import run_sweep
    from hil.sweep.spec import load_spec

    points = load_spec(args.spec)
    return _run_study(args, "points", lambda executor: run_sweep(
        points, Path(args.out), executor, keep_logs=args.keep_logs, progress=not args.no_progress),
        lambda r: f"{r.points} points: {r.done_before} done before, {r.ran} run now")


def cmd_tune(args: argparse.Namespace) -> int:
    require("tune", "study", *(["cluster"] if args.scheduler else []))
    from hil.tune.run import run_tune
    from hil.tune.spec import load_tune_spec, with_trials

    tune = load_tune_spec(args.spec)
    tune = tune if args.trials is None else with_trials(tune, args.trials)
    return _run_study(args, "trials", lambda executor: run_tune(
        tune, Path(args.out), executor, progress=not args.no_progress),
        lambda r: f"{r.runs} runs: {r.done_before} done before, {r.runs - r.done_before} run now")


def cmd_config(args: argparse.Namespace) -> int:
    """The effective configuration, checked as a run checks it, as YAML: saved to a file it is
    a profile that `--config FILE` loads back to the same configuration."""
    _, text = _load(args, [])
    print(text, end="")
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    from hil.runtime.emulate import emulate

    config, _ = _load(args, _bus_sets(args.bus))
    return emulate(config)


def _print(result: Any, as_json: bool, formatter: Callable[[Any], str]) -> None:
    print(to_json(result) if as_json else formatter(result))


def to_json(result: Any) -> str:
    """Strict JSON, as jq or any other reader takes it: a metric that is not finite (an
    overflow over a damaged log's values) is null, as one without samples is."""
    return json.dumps(_finite(result), indent=2, allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def cmd_inspect(args: argparse.Namespace) -> int:
    """One log: its object / table. Several: a list / one row each; a file that is not a log
    is named on stderr and the others are still shown (exit 2)."""
    from hil.log.mcapio import LogError
    from hil.offline.summary import format_inspect, format_inspect_rows, inspect_log

    if len(args.logs) == 1:
        _print(inspect_log(Path(args.logs[0])), args.json, format_inspect)
        return 0
    results, bad = [], 0
    for log in args.logs:
        try:
            results.append(inspect_log(Path(log)))
        except (LogError, OSError) as err:
            print(f"hil inspect: {err}", file=sys.stderr)
            bad += 1
    if results:
        _print(results, args.json, format_inspect_rows)
    return EXIT_BAD_INPUT if bad else 0


def cmd_plot(args: argparse.Namespace) -> int:
    require("plot", "plot")
    from hil.offline.plot import plot_log

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_suffix("")
    for path in plot_log(log, out):
        print(path)
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from hil.offline.identify import format_identify, run_identify

    if args.plot:
        require("identify --plot", "plot")
    validate, plot = (Path(p) if p else None for p in (args.validate, args.plot))
    result = run_identify([Path(p) for p in args.logs], Path(args.out), args.cutoff_hz, validate, plot)
    _print(result, args.json, format_identify)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hil.offline.compare import compare_logs, compare_plots, format_compare

    if len(args.logs) < 2:
        raise BadInput("expected two or more logs (ratios are to the first)")
    if args.out:
        require("compare --out", "plot")
    logs = [Path(p) for p in args.logs]
    result = compare_logs(*logs)
    plots = compare_plots(logs[0], logs[1], Path(args.out), more=logs[2:]) if args.out else []
    _print(result, args.json, format_compare)
    for path in plots:
        print(path, file=sys.stderr)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from hil.offline.replay import format_replay, replay_log

    result = replay_log(Path(args.log))
    _print(result, args.json, format_replay)
    return 0 if result["identical"] or result["pacing"] != "lockstep" else 1


def cmd_export(args: argparse.Namespace) -> int:
    from hil.offline.export import export_log

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_suffix(".log" if args.format == "candump" else ".csv")
    n = export_log(log, args.format, out, args.absolute_time)
    print(f"{out}: {n} {'frames' if args.format == 'candump' else 'rows'}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from hil.offline.recover import format_recover, recover_log

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_name(log.stem + "-recovered.mcap")
    _print(recover_log(log, out), args.json, format_recover)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """Serves until SIGINT or SIGTERM, its only way to end: exit 0 then."""
    require("view", "live")
    from hil.offline.view import view_log

    if not 0 <= args.port <= 65535:
        raise BadInput(f"--port {args.port}: expected 0..65535")
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_interrupt)
    try:
        return view_log(Path(args.log), args.port)
    except KeyboardInterrupt:
        return 0
    except RuntimeError as err:  # the SDK's server could not bind
        raise BadInput(f"--port {args.port}: cannot serve ({err})") from None


def cmd_doctor(args: argparse.Namespace) -> int:
    from hil.runtime.doctor import format_checks, run_doctor, run_eds_check

    config, _ = _load(args, _bus_sets(args.bus))
    checks = run_eds_check(config, args.eds) if args.eds else run_doctor(config, args.bus)
    print(format_checks(checks))
    return 1 if any(c.status == "fail" for c in checks) else 0


def cmd_vcan(args: argparse.Namespace) -> int:
    """The repository's launcher (tools/vcan) in this process's place: its exit status is
    CMD's, 2 if it could not give CMD a vcan0. It is dev tooling a wheel does not carry."""
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        raise BadInput("no command given: hil vcan [--uml|--native] -- CMD ...")
    if not VCAN_LAUNCHER.is_file():
        raise BadInput(f"the vcan launcher (tools/vcan) is not here ({VCAN_LAUNCHER.parent}): it lives in a "
                       "clone of the repository, not in an installed wheel; run hil vcan from a clone")
    boot = "import sys; sys.path.insert(0, sys.argv.pop(1)); from tools.vcan.launch import main; " \
           "sys.exit(main(sys.argv[1:]))"
    argv = [f"--{args.mode}", "--timeout", repr(args.timeout), "--mem", args.mem, "--", *cmd]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, "-c", boot, str(REPO_ROOT), *argv])
    return 0  # not reached: execv replaced this process


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    args: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


COMMANDS = [
    Command("run", "run the control loop (default: embedded emulator, DTSMNAC, 30 s, lockstep)",
            _args_run, cmd_run),
    Command("config", "print the effective configuration (--config, --set) as YAML, a profile --config "
            "loads", _args_config, cmd_config),
    Command("emulate", "run the emulated SR-800 drives on a CAN bus", _args_emulate, cmd_emulate),
    Command("inspect", "summarise one or more logs", _args_inspect, cmd_inspect),
    Command("plot", "figures of a log (PNG)", _args_plot, cmd_plot),
    Command("compare", "two or more logs side by side", _args_compare, cmd_compare),
    Command("replay", "re-run the logged controller on the logged inputs", _args_replay, cmd_replay),
    Command("identify", "identify the arm's model from logs into a --config profile (docs/robot.md)",
            _args_identify, cmd_identify),
    Command("export", "export frames (candump) or cycle records (csv)", _args_export, cmd_export),
    Command("recover", "rewrite an unfinished log as a complete one", _args_recover, cmd_recover),
    Command("view", "serve a log over the Foxglove WebSocket protocol, with playback", _args_view, cmd_view),
    Command("doctor", "check this machine and bus for real-time CAN", _args_doctor, cmd_doctor),
    Command("sweep", "run a grid / Monte Carlo of lockstep runs (docs/sweep.md)", _args_sweep, cmd_sweep),
    Command("tune", "tune controllers' parameters with Optuna, the same budget each, then run the best "
            "on held-out scenarios (docs/sweep.md)", _args_tune, cmd_tune),
    Command("vcan", "run a command with SocketCAN vcan0 up, natively or in User-Mode Linux (from a clone)",
            _args_vcan, cmd_vcan),
]


class _Version(argparse.Action):
    """--version: the installed distribution's version, looked up only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str = "show the version and exit") -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[override]
        print(f"hil {_version()}")
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser; with `only`, only that command's arguments are added (the others
    are listed, as `hil --help` shows them): their help text reads configs/default.yaml."""
    parser = _Parser(prog="hil", description="SR-800 hardware-in-the-loop CAN bridge. "
                     "`hil COMMAND --help` for a command's flags.")
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for c in COMMANDS:
        p = sub.add_parser(c.name, help=c.help, description=c.help)
        if only is None or c.name == only:
            c.args(p)
    return parser


def _command_of(argv: list[str]) -> str:
    """The command an argument list names (its first word; the top level has only flags), or
    "" for none: the only one whose arguments the parser needs."""
    return argv[0] if argv and not argv[0].startswith("-") else ""


def _run(args: argparse.Namespace) -> int:
    from configs import ConfigError
    from drivers.bus import BusOpenError
    from hil.log.mcapio import LogError

    try:
        return next(c for c in COMMANDS if c.name == args.command).run(args)
    except BusOpenError as err:
        hint = ""
        if getattr(err.__cause__, "errno", None) == 97:  # EAFNOSUPPORT: no CAN in this kernel
            hint = ("; run it inside User-Mode Linux with `hil vcan --uml -- hil ...`, "
                    "and see what this machine lacks with `hil doctor`")
        elif "Unknown interface type" in str(err):
            hint = "; --bus takes INTERFACE:CHANNEL, e.g. socketcan:vcan0 (python-can's interface names)"
        print(f"hil {args.command}: {err}{hint}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # an OSError, but no bad input: main() ends quietly
        raise
    except (ConfigError, BadInput, LogError, OSError) as err:
        print(f"hil {args.command}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MissingExtra as err:
        print(err, file=sys.stderr)
        return EXIT_BAD_INPUT
    except ModuleNotFoundError as err:  # an optional library a check did not foresee: its extra
        extra = extra_of(err.name)
        if extra is None:
            raise
        print(MissingExtra(args.command, extra, [err.name.split(".")[0]]), file=sys.stderr)
        return EXIT_BAD_INPUT


def _quiet_stdout() -> None:
    """The reader of stdout went away (`hil ... | head`): what is left to print goes nowhere,
    the interpreter's own flush at exit included."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run one command. What a log reader passed over (PartialLogWarning) becomes one
    "warning:" line each on stderr, and an offline command that succeeded on such a log
    exits EXIT_PARTIAL: the result is there, but it is not the whole log (docs/logs.md).
    A command that ends in bad input says only its one line; a closed stdout ends it quietly
    (128 + SIGPIPE, as a Unix tool), a SIGINT with one line (128 + SIGINT)."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(only=_command_of(argv))
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    from hil.log.mcapio import PartialLogWarning

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PartialLogWarning)
            code = _run(args)
            sys.stdout.flush()
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_SIGPIPE
    except KeyboardInterrupt:
        print(f"\nhil {args.command}: interrupted (SIGINT)", file=sys.stderr)
        return EXIT_SIGINT
    partial = False
    for w in caught:
        if issubclass(w.category, PartialLogWarning):
            if code == EXIT_BAD_INPUT:
                continue
            print(f"hil {args.command}: warning: {w.message}", file=sys.stderr)
            partial = True
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return EXIT_PARTIAL if partial and code == 0 and args.command in OFFLINE else code


if __name__ == "__main__":
    sys.exit(main())
