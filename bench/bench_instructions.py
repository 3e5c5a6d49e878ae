"""Instructions per lockstep cycle, counted by valgrind's callgrind: a figure the VM's noise
cannot move.

    .venv/bin/python -m bench.bench_instructions [--cycles 1000 4000] [--no-log] [--kind dtsmnac]

Why: on these shared 2-core VMs the same tree runs 15× and 20× real time a few minutes apart,
so a change worth 3 % cannot be seen in wall time without many interleaved runs
(bench/bench_ab.py). callgrind counts the instructions the process executes, the same on a
busy machine as on an idle one; fewer instructions is not always less time (cache misses
count for nothing here), but for interpreted Python the two move together, so this is the
figure to steer a micro-change by and bench_ab the one to report.

Two figures, each the difference of two runs of different length divided by the extra
cycles (start-up, imports and the log's close cancel out):
  loop      the real `ControlLoop.run()` against the embedded emulator (bench_cycle's
            `run_cycles`), logging on unless --no-log; the writer process is not counted
            (callgrind follows only the process it started)
  emulator  the emulated drives and plant alone: the master's frames of one default run,
            recorded once, replayed into a fresh `Emulator`; prints the fingerprint of every
            frame it sent back, which must not change when only speed should
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def recorded_frames(kind: str, cycles: int) -> list[tuple[int, bytes]]:
    """(arbitration id, data) of every frame the master sends in one lockstep run."""
    from bench.bench_cycle import assembled, bench_config, bring_up_and_run

    cfg = bench_config([f"controller.kind={kind}", f"loop.duration_s={cycles * 1e-3}"])
    frames: list[tuple[int, bytes]] = []
    with assembled(cfg, None) as (loop, logger, bus):
        send = bus.send

        def recording(msg, timeout=None):
            frames.append((msg.arbitration_id, bytes(msg.data)))
            return send(msg, timeout)

        bus.send = recording
        bring_up_and_run(cfg, loop, logger)
    return frames


def replay(frames: list[tuple[int, bytes]], repeats: int) -> tuple[str, int]:
    """Feed `frames` to a fresh default Emulator `repeats` times; returns the fingerprint of
    what it sent back the first time (stamps, ids, data) and the SYNCs of one pass."""
    import can

    from bench.bench_cycle import bench_config
    from drivers.sr800sim.emulator import Emulator

    cfg = bench_config()
    msgs = [can.Message(arbitration_id=cob, data=data, is_extended_id=False) for cob, data in frames]
    digest = hashlib.sha1()
    syncs = 0
    for rep in range(repeats):
        emulator = Emulator(cfg)
        outbox = emulator.outbox
        for msg in msgs:
            emulator.receive(msg)
            while outbox:
                out = outbox.popleft()
                if rep == 0:
                    digest.update(repr((out.timestamp, out.arbitration_id, bytes(out.data))).encode())
        syncs = emulator.stats["syncs"]
    return digest.hexdigest()[:16], syncs


def _callgrind_total(argv: list[str], out_dir: Path) -> int:
    """Instructions the command executed (its own process only)."""
    out = out_dir / f"callgrind.{len(list(out_dir.iterdir()))}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *argv],
                   cwd=ROOT, check=True, capture_output=True, timeout=1800)
    for line in out.read_text(errors="replace").splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1])
    raise RuntimeError(f"no totals in {out}")


def _child(args: argparse.Namespace) -> int:
    """What runs under valgrind: one loop run, or a replay of `args.frames`."""
    if args.frames:
        frames = [(cob, bytes.fromhex(data)) for cob, data in json.loads(Path(args.frames).read_text())]
        fingerprint, syncs = replay(frames, args.repeats)
        print(json.dumps({"fingerprint": fingerprint, "syncs": syncs}))
        return 0
    from bench.bench_cycle import run_cycles

    with tempfile.TemporaryDirectory() as logs:
        res = run_cycles(args.kind, args.child_cycles, not args.no_log, Path(logs), False)
    print(json.dumps({"cycles": res["cycles"], "trip": res["trip"]}))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, nargs=2, default=[1000, 4000], metavar=("SHORT", "LONG"))
    ap.add_argument("--kind", default="dtsmnac")
    ap.add_argument("--no-log", action="store_true")
    ap.add_argument("--child-cycles", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--frames", help=argparse.SUPPRESS)
    ap.add_argument("--repeats", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_cycles or args.frames:
        return _child(args)
    if shutil.which("valgrind") is None:
        print("bench_instructions: valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    short, long = args.cycles
    me = [sys.executable, "-m", "bench.bench_instructions", "--kind", args.kind]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        runs = [_callgrind_total([*me, "--child-cycles", str(n)] + (["--no-log"] if args.no_log else []), out)
                for n in (short, long)]
        per_cycle = (runs[1] - runs[0]) / (long - short)
        recorded = recorded_frames(args.kind, long)
        frames = out / "frames.json"
        frames.write_text(json.dumps([(cob, data.hex()) for cob, data in recorded]))
        fingerprint, syncs = replay(recorded, 1)
        passes = [_callgrind_total([*me, "--frames", str(frames), "--repeats", str(r)], out) for r in (1, 3)]
        per_sync = (passes[1] - passes[0]) / (2 * syncs)
    print(f"loop ({args.kind}, lockstep, logging {'off' if args.no_log else 'on'}): "
          f"{per_cycle:,.0f} instructions a cycle")
    print(f"emulator alone: {per_sync:,.0f} instructions a SYNC (replies' fingerprint {fingerprint})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
