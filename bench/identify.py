"""`python -m bench.identify`: the README's identification tables, made by the commands a user types.

On two plants off nominal (PLANTS; no test names them) it runs the excitation with PID (`hil run
--set trajectory.kind=excitation`) on clean encoders and with 0.5 and 1 count of encoder noise and
identifies the arm from each (`hil identify ... --validate` on an eight it was not fitted on). Then it
tracks the default ellipse with computed torque, PID + feedforward and DTSMNAC, with three `model`
sections: the paper's constants (the default), the profile identified with PROFILE_NOISE, and the
emulator's true parameters (an oracle profile: the floor any identification can reach), on clean
encoders and with PROFILE_NOISE of noise. Each run's last-lap error is given twice: as `hil inspect`
measures it (from the encoder) and as the arm really tracked (bench/truth.py retraces the plant): with
encoder noise the measured error holds the sensor's noise, which no model can remove.
The tables go into README.md between the identify markers; nothing else changes.

    .venv/bin/python -m bench.identify [--out DIR]      # ~6 min (its runs one after another)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from bench.truth import true_summary
from configs import load
from drivers.sr800sim.plant import SR800Plant
from hil.log.mcapio import read_log
from numeric.regressor import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BEGIN, END = "<!-- identify:begin -->", "<!-- identify:end -->"
PLANTS = {
    "A": {"plant.scale.inertia": 1.5, "plant.scale.viscous": 0.7, "plant.scale.coulomb": 1.8,
          "plant.payload_kg": 3.0},
    "B": {"plant.scale.inertia": 1.3, "plant.scale.coulomb": 1.5, "plant.payload_kg": 2.0},
}
ID_NOISE = (0.0, 0.5, 1.0)   # encoder noise (counts RMS) of the excitation runs identified
PROFILE_NOISE = 0.5          # the profile the tracking runs use, and the noisy tracking runs' noise
MODELS = ("paper", "identified", "true")
KINDS = ("computed_torque", "pid_ff", "dtsmnac")
TRACK_S = 22.0               # the approach and two laps of the ellipse: the last lap is [10, 20) s


def hil(plant: dict[str, float], *args: str, noise: float = 0.0) -> str:
    sets = {**plant, "plant.encoder_noise_counts": noise}
    extra = [a for k, v in sets.items() for a in ("--set", f"{k}={v}")] if args[0] == "run" else []
    out = subprocess.run([sys.executable, "-m", "hil", *args, *extra], capture_output=True, text=True,
                         cwd=ROOT, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench.identify: hil {' '.join(args)} failed: {out.stderr.strip()}")
    return out.stdout


def true_parameters(plant: dict[str, float]) -> dict[str, float]:
    cfg = load(None, [f"{k}={v}" for k, v in plant.items()])
    found = SR800Plant(cfg.plant, cfg.robot, cfg.loop.period_s).base_parameters()
    return dict(zip(PARAMETERS, found, strict=True))


def oracle_profile(truth: dict[str, float], path: Path) -> Path:
    """A `--config` profile holding the emulator's true parameters as the `model` section."""
    t = [truth[p] for p in PARAMETERS]
    model = {"form": "base", "a1_kgm2": t[0], "a2_kgm2": t[1], "a3_kgm2": t[2], "b_kgm2": t[3],
             "viscous_nms_rad": t[4:6], "coulomb_nm": t[6:8]}
    path.write_text("# the emulator's true parameters (python -m bench.identify)\n"
                    + yaml.safe_dump({"model": model}))
    return path


def identify(plant: dict[str, float], out: Path, noise: float) -> dict[str, Any]:
    exc, val, profile = (out / f"{name}-{noise:g}{ext}" for name, ext in
                         (("excitation", ".mcap"), ("validation", ".mcap"), ("arm", ".yaml")))
    hil(plant, "run", "--controller", "pid", "--set", "trajectory.kind=excitation", "--duration", "32",
        "--no-progress", "--log", str(exc), "--overwrite", noise=noise)
    hil(plant, "run", "--controller", "pid", "--set", "trajectory.kind=eight", "--duration", "12",
        "--no-progress", "--log", str(val), "--overwrite", noise=noise)
    return {**json.loads(hil(plant, "identify", str(exc), "--out", str(profile), "--validate", str(val),
                             "--json")), "profile": str(profile)}


def track(plant: dict[str, float], out: Path, kind: str, profile: Path | None,
          noise: float) -> dict[str, Any]:
    """One ellipse run: the last-lap RMS (and max) Cartesian error, measured and true, µm."""
    log = out / f"{kind}-{profile.stem if profile else 'paper'}-{noise:g}.mcap"
    extra = ["--config", str(profile)] if profile else []
    hil(plant, "run", "--controller", kind, *extra, "--duration", str(TRACK_S), "--no-progress", "--log",
        str(log), "--overwrite", noise=noise)
    measured = json.loads(hil(plant, "inspect", str(log), "--json"))
    true = true_summary(read_log(log, frames=False))
    out = {"exit": measured["exit_reason"]}
    for name, m in (("measured", measured), ("true", true)):
        out[f"{name}_um"] = 1e6 * m["rms_cartesian_error_last_lap_m"]
        out[f"max_{name}_um"] = 1e6 * m["max_cartesian_error_m"]
    return out


def measure_plant(plant: dict[str, float], out: Path) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    truth = true_parameters(plant)
    found = {f"{noise:g}": identify(plant, out, noise) for noise in ID_NOISE}
    profiles = {"paper": None, "identified": Path(found[f"{PROFILE_NOISE:g}"]["profile"]),
                "true": oracle_profile(truth, out / "true.yaml")}
    tracking = {f"{kind}/{model}/{noise:g}": track(plant, out, kind, profiles[model], noise)
                for kind in KINDS for noise in (0.0, PROFILE_NOISE) for model in MODELS}
    return {"plant": plant, "truth": truth, "identify": found, "tracking": tracking}


def worst_error(found: dict[str, Any], truth: dict[str, float], names: tuple[str, ...]) -> float:
    """The largest relative error (%) of the parameters `names`."""
    return max(abs(found["parameters"][p]["value"] / truth[p] - 1.0) for p in names) * 100.0


def above_floor(err: float, floor: float) -> float:
    """The part of an RMS error above the floor's, µm (errors add in squares): 0 at or below it."""
    return math.sqrt(max(err * err - floor * floor, 0.0))


def render(data: dict[str, Any], commit: str) -> str:
    day = dt.date.today().isoformat()
    plants = "; ".join(f"{name}: " + ", ".join(f"`{k}={v}`" for k, v in d["plant"].items())
                       for name, d in data.items())
    lines = [f"Written by `.venv/bin/python -m bench.identify` on {day} at commit {commit}. Plants off "
             f"nominal (the other plant keys at their defaults): {plants}. Each identified from a 32 s "
             "excitation run with PID; its torque predicted on a 12 s eight it was not fitted on:", "",
             "| plant | encoder noise (counts RMS) | condition number | worst inertial error | worst "
             "friction error | validation: torque error / RMS torque |", "|---|---|---|---|---|---|"]
    for name, d in data.items():
        for noise, f in d["identify"].items():
            lines.append(f"| {name} | {noise} | {f['condition_number']:.3g} | "
                         f"{worst_error(f, d['truth'], PARAMETERS[:4]):.2f} % | "
                         f"{worst_error(f, d['truth'], PARAMETERS[4:]):.2f} % | "
                         f"{100 * f['validation']['relative_error']:.2f} % |")
    names = list(data)
    lines += ["", f"The profiles the tracking below uses ({PROFILE_NOISE:g} count of noise):", "",
              "| parameter | " + " | ".join(f"{n}: true | {n}: identified ± std | error" for n in names)
              + " |",
              "|---|" + "---|---|---|" * len(names)]
    for p in PARAMETERS:
        cells = []
        for d in data.values():
            got = d["identify"][f"{PROFILE_NOISE:g}"]["parameters"][p]
            cells += [f"{d['truth'][p]:.5g}", f"{got['value']:.5g} ± {got['std']:.2g}",
                      f"{100 * (got['value'] / d['truth'][p] - 1):+.2f} %"]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    lines += ["", f"Tracking the default ellipse ({TRACK_S:g} s, last-lap RMS Cartesian error, µm, max in "
              "brackets) with the paper's constants (the default `model`), the identified profile "
              "(`--config PROFILE.yaml`) and the emulator's true parameters (the floor: no model does "
              "better). *Measured* is `hil inspect`'s figure, from the encoder; *true* is where the arm "
              "really was (`bench/truth.py` retraces the emulator's plant under the logged torque), which "
              "holds the encoder's half-count floor offset (it reads the bottom of a count: ~0.5 count per "
              "joint, 6-7 µm here) but not its noise. *Above the floor* is the true error's part the model "
              "leaves (errors add in squares: √(e² − e_true params²)).", "",
              "| plant | controller | encoders | measured: paper | identified | true params | better by | "
              "true: paper | identified | true params | better by | above the floor: paper → identified |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in data.items():
        for kind in KINDS:
            for noise in (0.0, PROFILE_NOISE):
                t = {m: d["tracking"][f"{kind}/{m}/{noise:g}"] for m in MODELS}
                cells = [name, kind, "clean" if noise == 0.0 else f"{noise:g} count noise"]
                for key in ("measured", "true"):
                    cells += [f"{t[m][f'{key}_um']:.2f} ({t[m][f'max_{key}_um']:.0f})" for m in MODELS]
                    cells.append(f"{t['paper'][f'{key}_um'] / t['identified'][f'{key}_um']:.2f}×")
                floor = t["true"]["true_um"]
                cells.append(f"{above_floor(t['paper']['true_um'], floor):.2f} → "
                             f"{above_floor(t['identified']['true_um'], floor):.2f}")
                lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.identify", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path,
                        help="folder for the logs and the profiles (default: a temporary one)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        data = {name: measure_plant(plant, out / name) for name, plant in PLANTS.items()}
        (out / "identify.json").write_text(json.dumps(data, indent=1, default=str))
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
