"""The `hil` command line (docs/design.md §8). Bad input exits 2 with one line, never a traceback."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import warnings
from pathlib import Path

import yaml

from configs import CONTROLLERS, ConfigError, to_dict
from configs import load as load_config
from drivers.bus import BusOpenError
from hil.log.mcapio import LogError, PartialLogWarning

EXIT_PARTIAL = 1  # an offline command's result is partial: the log was damaged or foreign in part
EXIT_BAD_INPUT = 2
OFFLINE = {"inspect", "plot", "compare", "replay", "export", "recover"}


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line and exits 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


class BadInput(Exception):
    """Any user mistake that should end in one line and exit 2."""


def _config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="YAML profile over configs/default.yaml")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable), e.g. plant.payload_kg=2.0")


def _bus_sets(spec: str | None) -> list[str]:
    if spec is None:
        return []
    interface, _, channel = spec.partition(":")
    if not interface:
        raise BadInput(f"--bus {spec!r}: expected INTERFACE:CHANNEL, e.g. socketcan:vcan0")
    sets = [f"bus.interface={interface}"]
    if channel:
        sets.append(f"bus.channel={channel}")
    return sets


def _live_sets(spec: str | None) -> list[str]:
    """--live [HOST:]PORT as live.host / live.port (the host only if given: 127.0.0.1 otherwise)."""
    if spec is None:
        return []
    host, _, port = spec.rpartition(":")
    if not port.isdigit() or int(port) > 65535 or (":" in spec and not host):
        raise BadInput(f"--live {spec!r}: expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765")
    return [f"live.port={int(port)}"] + ([f"live.host={json.dumps(host.strip('[]'))}"] if host else [])


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hil", description="SR-800 hardware-in-the-loop CAN bridge")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run the control loop (default: embedded emulator, DTSMNAC, 30 s)")
    _config_args(run)
    run.add_argument("--controller", choices=list(CONTROLLERS))
    run.add_argument("--duration", type=float, metavar="SECONDS")
    run.add_argument("--pacing", choices=["lockstep", "realtime"])
    run.add_argument("--bus", metavar="INTERFACE:CHANNEL")
    run.add_argument("--log", metavar="PATH")
    run.add_argument("--require-rt", action="store_true", help="refuse to start without full real-time setup")
    run.add_argument("--torque-off", action="store_true",
                     help="read encoders, command zero torque (wiring, direction and scaling check)")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument("--live", metavar="[HOST:]PORT",
                     help="serve the run over the Foxglove WebSocket protocol (host 127.0.0.1 unless given)")

    emulate = sub.add_parser("emulate", help="run the emulated SR-800 drives on a CAN bus")
    _config_args(emulate)
    emulate.add_argument("--bus", metavar="INTERFACE:CHANNEL")

    inspect = sub.add_parser("inspect", help="summarise a log")
    inspect.add_argument("log")
    inspect.add_argument("--json", action="store_true")

    plot = sub.add_parser("plot", help="figures of a log (PNG)")
    plot.add_argument("log")
    plot.add_argument("--out", metavar="DIR")

    compare = sub.add_parser("compare", help="two logs side by side")
    compare.add_argument("log_a")
    compare.add_argument("log_b")
    compare.add_argument("--json", action="store_true")
    compare.add_argument("--out", metavar="DIR", help="also write overlaid plots here")

    replay = sub.add_parser("replay", help="re-run the logged controller on the logged inputs")
    replay.add_argument("log")
    replay.add_argument("--json", action="store_true")

    export = sub.add_parser("export", help="export frames (candump) or cycle records (csv)")
    export.add_argument("log")
    export.add_argument("--format", required=True, choices=["candump", "csv"])
    export.add_argument("--out", metavar="PATH")
    export.add_argument("--absolute-time", action="store_true", help="candump: epoch times")

    recover = sub.add_parser("recover", help="rewrite an unfinished log as a complete one")
    recover.add_argument("log")
    recover.add_argument("--out", metavar="PATH")

    view = sub.add_parser("view", help="serve a log over the Foxglove WebSocket protocol, with playback")
    view.add_argument("log")
    view.add_argument("--port", type=int, default=8765, metavar="PORT", help="on 127.0.0.1 (0: any port)")

    doctor = sub.add_parser("doctor", help="check this machine and bus for real-time CAN")
    _config_args(doctor)
    doctor.add_argument("--bus", metavar="INTERFACE:CHANNEL")
    doctor.add_argument("--eds", metavar="FILE", help="check a drive's EDS/DCF for what the bridge needs")

    sweep = sub.add_parser("sweep", help="run a grid / Monte Carlo of lockstep runs (docs/sweep.md)")
    sweep.add_argument("spec", metavar="SPEC.yaml")
    sweep.add_argument("--out", required=True, metavar="DIR", help="results, journal and figures (resumable)")
    sweep.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the cores)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler instead")
    sweep.add_argument("--keep-logs", action="store_true", help="keep each run's MCAP log in DIR/logs/")
    sweep.add_argument("--no-progress", action="store_true")

    return parser


def _load(args: argparse.Namespace, extra: list[str]) -> tuple[dict, str]:
    sets = list(args.sets) + extra
    config = load_config(args.config, sets)
    header = [f"# effective configuration; profile: {args.config or 'configs/default.yaml'}"]
    header += [f"# --set {s}" for s in sets]
    return config, "\n".join(header) + "\n" + yaml.safe_dump(to_dict(config), sort_keys=False)


def cmd_run(args: argparse.Namespace) -> int:
    """A run handles SIGINT/SIGTERM itself from its first step to its closed log; a SIGINT
    before (while the code loads) means nothing was run, one after cuts the summary short:
    each one line, never a traceback."""
    try:
        from hil.runtime.run import run

        config, text = _load(args, _run_sets(args))
    except KeyboardInterrupt:
        print("hil run: interrupted (SIGINT) before the run started; nothing was run", file=sys.stderr)
        return 128 + signal.SIGINT
    summary = run(config, text, sys.argv, torque_off=args.torque_off)
    if summary["log"] is not None:
        try:
            _print_run_summary(Path(summary["log"]), summary)
        except KeyboardInterrupt:
            print(f"log: {summary['log']} (summary cut short by SIGINT)")
    return summary["exit_code"]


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
    if args.require_rt:
        extra.append("realtime.require=true")
    if args.no_progress or not sys.stderr.isatty():
        extra.append("loop.progress=false")
    return extra


def _print_run_summary(path: Path, summary: dict) -> None:
    from hil.offline.summary import format_inspect, inspect_log

    try:
        print(format_inspect(inspect_log(path)))
    except Exception as err:  # the run's outcome is already decided; say what failed to read
        print(f"(could not summarise {path}: {err})", file=sys.stderr)
        print(json.dumps(summary, indent=2))
    print(f"log: {path}")
    if summary["exit_code"]:
        print(f"stopped: {summary['exit_reason']}", file=sys.stderr)


def _raise_interrupt(signum: int, _frame) -> None:
    raise KeyboardInterrupt(signum)


def cmd_sweep(args: argparse.Namespace) -> int:
    from hil.sweep.engine import WORKER_STDERR, run_sweep
    from hil.sweep.executor import ExecutorError, make_executor
    from hil.sweep.journal import JournalError
    from hil.sweep.spec import load_spec

    if args.workers is not None and (args.workers < 1 or args.scheduler):
        raise BadInput("--workers: expected N >= 1, and not with --scheduler (the cluster has its own)")
    points = load_spec(args.spec)
    try:
        executor = make_executor(args.workers, args.scheduler, Path(args.out) / WORKER_STDERR)
    except ExecutorError as err:
        raise BadInput(str(err)) from None
    for sig in (signal.SIGINT, signal.SIGTERM):  # as hil run, also where a shell left SIGINT ignored
        signal.signal(sig, _raise_interrupt)
    try:
        result = run_sweep(points, Path(args.out), executor, keep_logs=args.keep_logs,
                           progress=not args.no_progress)
    except JournalError as err:
        raise BadInput(str(err)) from None
    except ExecutorError as err:
        print(f"hil sweep: {err}; run it again to finish the missing points", file=sys.stderr)
        return 1
    except KeyboardInterrupt as stop:
        print("hil sweep: interrupted; run it again to finish the missing points", file=sys.stderr)
        return 128 + (stop.args[0] if stop.args else signal.SIGINT)
    print(result.summary, end="")
    print(f"{result.points} points: {result.done_before} done before, {result.ran} run now", file=sys.stderr)
    for path in result.files:
        print(path)
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    from hil.runtime.emulate import emulate

    config, _ = _load(args, _bus_sets(args.bus))
    return emulate(config)


def _print(result: dict, as_json: bool, formatter) -> None:
    print(json.dumps(result, indent=2) if as_json else formatter(result))


def cmd_inspect(args: argparse.Namespace) -> int:
    from hil.offline.summary import format_inspect, inspect_log

    _print(inspect_log(Path(args.log)), args.json, format_inspect)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from hil.offline.plot import plot_log

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_suffix("")
    for path in plot_log(log, out):
        print(path)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hil.offline.compare import compare_logs, compare_plots, format_compare

    result = compare_logs(Path(args.log_a), Path(args.log_b))
    plots = compare_plots(Path(args.log_a), Path(args.log_b), Path(args.out)) if args.out else []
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
    from hil.offline.recover import recover_log

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_name(log.stem + "-recovered.mcap")
    print(json.dumps(recover_log(log, out), indent=2))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """Serves until SIGINT or SIGTERM, its only way to end: exit 0 then."""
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


COMMANDS = {
    "run": cmd_run, "emulate": cmd_emulate, "inspect": cmd_inspect, "plot": cmd_plot,
    "compare": cmd_compare, "replay": cmd_replay, "export": cmd_export, "recover": cmd_recover,
    "doctor": cmd_doctor, "sweep": cmd_sweep, "view": cmd_view,
}


def _run(args: argparse.Namespace) -> int:
    try:
        return COMMANDS[args.command](args)
    except (ConfigError, BadInput, BusOpenError, LogError, OSError) as err:
        print(f"hil {args.command}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT


def main(argv: list[str] | None = None) -> int:
    """Run one command. What a log reader passed over (PartialLogWarning) becomes one
    "warning:" line each on stderr, and an offline command that succeeded on such a log
    exits EXIT_PARTIAL: the result is there, but it is not the whole log (docs/logs.md).
    A command that ends in bad input says only its one line."""
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PartialLogWarning)
        code = _run(args)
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
