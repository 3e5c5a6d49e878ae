"""`python -m bench.identify`: the README's identification table, made by the commands a user types.

On one plant off nominal (PLANT: heavier arm, a 3 kg payload, other friction), it runs the
excitation with PID and encoder noise (`hil run --set trajectory.kind=excitation`), identifies
the arm (`hil identify ... --validate` on an eight it was not fitted on), then tracks the
default ellipse with computed torque, PID + feedforward and DTSMNAC twice each, with the
paper's constants (the default `model`) and with the identified profile (`--config
PROFILE.yaml`), on clean encoders and with the same noise.
The table goes into README.md between the identify markers; nothing else changes.

    .venv/bin/python -m bench.identify [--out DIR]      # ~4 min on 2 cores
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from configs import load
from drivers.sr800sim.plant import SR800Plant
from numeric.regressor import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BEGIN, END = "<!-- identify:begin -->", "<!-- identify:end -->"
PLANT = {"plant.scale.inertia": 1.5, "plant.scale.viscous": 0.7, "plant.scale.coulomb": 1.8,
         "plant.payload_kg": 3.0}
NOISE = 0.5           # encoder noise (counts RMS) of the excitation and of the noisy tracking runs
KINDS = ("computed_torque", "pid_ff", "dtsmnac")
TRACK_S = 22.0        # the approach and two laps of the ellipse: the last lap is [10, 20) s


def hil(*args: str, noise: float = 0.0) -> str:
    plant = {**PLANT, "plant.encoder_noise_counts": noise}
    sets = [a for k, v in plant.items() for a in ("--set", f"{k}={v}")]
    out = subprocess.run([sys.executable, "-m", "hil", *args, *(sets if args[0] == "run" else [])],
                         capture_output=True, text=True, cwd=ROOT, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench.identify: hil {' '.join(args)} failed: {out.stderr.strip()}")
    return out.stdout


def true_parameters() -> tuple[float, ...]:
    cfg = load(None, [f"{k}={v}" for k, v in PLANT.items()])
    return SR800Plant(cfg.plant, cfg.robot, cfg.loop.period_s).base_parameters()


def measure(out: Path) -> dict[str, Any]:
    exc, val, profile = out / "excitation.mcap", out / "validation.mcap", out / "arm.yaml"
    hil("run", "--controller", "pid", "--set", "trajectory.kind=excitation", "--duration", "32",
        "--no-progress", "--log", str(exc), "--overwrite", noise=NOISE)
    hil("run", "--controller", "pid", "--set", "trajectory.kind=eight", "--duration", "12",
        "--no-progress", "--log", str(val), "--overwrite", noise=NOISE)
    found = json.loads(hil("identify", str(exc), "--out", str(profile), "--validate", str(val), "--json"))
    tracking = {}
    for kind in KINDS:
        for noise in (0.0, NOISE):
            for model, extra in (("paper", []), ("identified", ["--config", str(profile)])):
                log = out / f"{kind}-{model}-{noise:g}.mcap"
                hil("run", "--controller", kind, *extra, "--duration", str(TRACK_S), "--no-progress",
                    "--log", str(log), "--overwrite", noise=noise)
                m = json.loads(hil("inspect", str(log), "--json"))
                tracking[f"{kind}/{model}/{noise:g}"] = {
                    "last_lap_rms_um": 1e6 * m["rms_cartesian_error_last_lap_m"],
                    "max_um": 1e6 * m["max_cartesian_error_m"], "exit": m["exit_reason"]}
    return {"identify": found, "truth": dict(zip(PARAMETERS, true_parameters(), strict=True)),
            "tracking": tracking}


def render(data: dict[str, Any], commit: str) -> str:
    found, truth = data["identify"], data["truth"]
    plant = ", ".join(f"`{k}={v}`" for k, v in PLANT.items())
    v = found["validation"]
    day = dt.date.today().isoformat()
    lines = [f"Written by `.venv/bin/python -m bench.identify` on {day} at commit {commit}. Plant: {plant}. "
             f"Identified from a 32 s excitation run with PID and {NOISE:g} count RMS encoder noise "
             f"(condition number {found['condition_number']:.3g}); its torque predicted on an eight it was "
             f"not fitted on: RMS error {100 * v['relative_error']:.2f} % of the RMS torque.", "",
             "| parameter | emulator's true | identified ± std | error |", "|---|---|---|---|"]
    for p in PARAMETERS:
        got = found["parameters"][p]
        lines.append(f"| {p} | {truth[p]:.5g} | {got['value']:.5g} ± {got['std']:.2g} | "
                     f"{100 * (got['value'] / truth[p] - 1):+.2f} % |")
    lines += ["", "Tracking the default ellipse on that plant (22 s, last-lap RMS Cartesian error, µm; "
              "max in brackets), the paper's constants (the default `model`) against the identified profile:",
              "", f"| controller | clean: paper | clean: identified | better by | {NOISE:g} count noise: "
              "paper | identified | better by |", "|---|---|---|---|---|---|---|"]
    t = data["tracking"]
    for kind in KINDS:
        cells = []
        for noise in (0.0, NOISE):
            a, b = t[f"{kind}/paper/{noise:g}"], t[f"{kind}/identified/{noise:g}"]
            ratio = a["last_lap_rms_um"] / b["last_lap_rms_um"]
            cells += [f"{a['last_lap_rms_um']:.2f} ({a['max_um']:.0f})", f"{b['last_lap_rms_um']:.2f} "
                      f"({b['max_um']:.0f})", f"{ratio:.2f}×"]
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.identify", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path,
                        help="folder for the logs and the profile (default: a temporary one)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        data = measure(out)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip() or "unknown"
    block = render(data, commit)
    text = README.read_text()
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    README.write_text(text[:start] + "\n" + block + "\n" + text[end:])
    print(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
