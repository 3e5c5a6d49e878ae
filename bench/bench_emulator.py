"""The emulated drives alone, per SYNC: the compiled steady cycle against the Python path, and
optionally against another commit, interleaved in one run.

    .venv/bin/python -m bench.bench_emulator [--cycles 5000] [--runs 5] [--ref REF]

The master's frames of one default lockstep run (DTSMNAC) are recorded once
(bench_instructions' `recorded_frames`), then replayed into a fresh default `Emulator` per
run: every `receive()` and the outbox emptied after it, timed as a whole in CPU time (these
VMs are shared: wall time counts the other tenants too), divided by the SYNCs; then once
more, untimed, keeping the replies. The cases alternate run by run: this tree (compiled
steady cycle), this tree with HIL_EMULATOR=python, and with --ref the same replay in a
worktree of REF (its own kernels, built first). Each prints the fingerprint of the frames
it sent back (stamps, ids, data): the same run gives the same fingerprint, whatever path
made it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# one timed replay in the tree it is started in (cwd): frames from a JSON file, prints
# "µs per SYNC" and the fingerprint
ONE_REPLAY = """
import hashlib, json, sys, time
sys.path.insert(0, ".")
import can
from bench.bench_cycle import bench_config
from drivers.sr800sim.emulator import Emulator
frames = [(cob, bytes.fromhex(data)) for cob, data in json.load(open(sys.argv[1]))]
msgs = [can.Message(arbitration_id=cob, data=data, is_extended_id=False) for cob, data in frames]
emulator = Emulator(bench_config())
outbox, receive = emulator.outbox, emulator.receive
t0 = time.process_time()
for msg in msgs:
    receive(msg)
    outbox.clear()
seconds = time.process_time() - t0
emulator, out = Emulator(bench_config()), []   # again, untimed, keeping what it sends
for msg in msgs:
    emulator.receive(msg)
    out.extend(emulator.outbox)
    emulator.outbox.clear()
digest = hashlib.sha1(repr([(m.timestamp, m.arbitration_id, bytes(m.data)) for m in out]).encode())
print(seconds / emulator.stats["syncs"] * 1e6, digest.hexdigest()[:16])
"""


def replay_in(tree: Path, frames: Path, python_path: bool) -> tuple[float, str]:
    env = dict(os.environ)
    env.pop("HIL_EMULATOR", None)
    if python_path:
        env["HIL_EMULATOR"] = "python"
    out = subprocess.run([sys.executable, "-c", ONE_REPLAY, str(frames)], cwd=tree, env=env,
                         capture_output=True, text=True, check=True, timeout=600)
    us, fingerprint = out.stdout.split()
    return float(us), fingerprint


def main() -> int:
    from bench.bench_instructions import recorded_frames

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--ref", help="also replay in this commit (any git revision)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hil-emu-") as tmp:
        frames = Path(tmp) / "frames.json"
        recorded = recorded_frames("dtsmnac", args.cycles)
        frames.write_text(json.dumps([(cob, data.hex()) for cob, data in recorded]))
        cases: dict[str, tuple[Path, bool]] = {"compiled": (ROOT, False), "python path": (ROOT, True)}
        other = Path(tmp) / "ref"
        if args.ref:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other),
                            args.ref], check=True)
            cases[args.ref] = (other, False)
        try:
            for tree, _ in set(cases.values()):
                subprocess.run([sys.executable, "-m", "numeric.aot"], cwd=tree, check=True,
                               capture_output=True, timeout=900)
            results: dict[str, list[tuple[float, str]]] = {name: [] for name in cases}
            for _ in range(args.runs):
                for name, (tree, python_path) in cases.items():
                    results[name].append(replay_in(tree, frames, python_path))
        finally:
            if args.ref:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)],
                               check=False)
    for name, runs in results.items():
        us = [u for u, _ in runs]
        print(f"{name:>12}: µs per SYNC {' '.join(f'{u:5.2f}' for u in us)} "
              f"(median {statistics.median(us):.2f})   fingerprints {' '.join(sorted({f for _, f in runs}))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
