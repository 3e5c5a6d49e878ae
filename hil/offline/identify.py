"""`hil identify LOG... --out PROFILE.yaml`: the arm's model from runs, for every model-based controller.

From one or more logs (an excitation run, `trajectory.kind: excitation`, is what makes the fit
well conditioned), the base parameters of the `model` section (form base; configs/schema.py
ModelConfig) by weighted least squares on the regressor (numeric/regressor.py), with the
zero-phase smoothing, row selection and outlier handling of numeric/identification.py. The
torque fitted is what the drives report (torque actual, 0x6077, in TPDO1 at SYNC k: the torque
over [t_k, t_{k+1}]), which a real drive measures and the bridge's own command only asks for.
`--validate LOG` predicts the torque of a run the fit has not seen and plots it against the
measured one. PROFILE.yaml is a `--config` profile holding the identified `model` section, with
a comment naming the logs it came from.
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import configs
from configs import ConfigError, get_dotted
from hil.log.mcapio import LogError, read_log
from hil.log.record import FLAG_STOPPING, FLAG_TORQUE_OFF
from hil.offline.outputs import check_output
from numeric.excitation import MAX_CONDITION
from numeric.identification import Fit, Smoothed, correlation_length, fit, smooth
from numeric.regressor import PARAMETERS, regressor

TORQUE = "drives' torque actual (0x6077), the torque over [t_k, t_k+1]"
MIN_SECONDS = 5.0          # of controlled motion in a log
MIN_SWING_RAD = 0.05       # a joint that moved less never moved
MIN_ROWS = 500             # usable equations per joint over all logs


@dataclass(frozen=True)
class Identified:
    """A fit and what it came from."""

    logs: tuple[str, ...]
    cutoff_hz: float
    fit: Fit

    def model(self) -> dict[str, Any]:
        """The `model` section of the profile (form base)."""
        th = [round(float(x), 6) for x in self.fit.theta]
        return {"form": "base", "a1_kgm2": th[0], "a2_kgm2": th[1], "a3_kgm2": th[2], "b_kgm2": th[3],
                "viscous_nms_rad": th[4:6], "coulomb_nm": th[6:8]}


def load_run(path: Path, cutoff_hz: float) -> Smoothed:
    """One log's smoothed samples; LogError naming what is missing if it cannot identify."""
    log = read_log(path, frames=False)
    r = log.records
    period = float(get_dotted(log.config, "loop.period_s", 0.001))
    controlling = (r["flags"] & (FLAG_STOPPING | FLAG_TORQUE_OFF)) == 0 if len(r) else np.zeros(0, bool)
    seconds = float(controlling.sum()) * period
    if seconds < MIN_SECONDS:
        raise LogError(f"{path}: too short: {seconds:.3g} s of controlled motion, identification needs at "
                       f"least {MIN_SECONDS:g} s (a lap or more of trajectory.kind: excitation)")
    fresh = np.stack([((r["samples"] >> (2 * j)) & 3) == 0 for j in (0, 1)], axis=1) & controlling[:, None]
    q = r["q"]
    for j in (0, 1):
        swing = float(np.ptp(q[fresh[:, j], j])) if fresh[:, j].any() else 0.0
        if swing < MIN_SWING_RAD:
            raise LogError(f"{path}: joint {j + 1} never moved (it swung {swing:.3g} rad): identification "
                           "needs both joints moving (run trajectory.kind: excitation)")
    return smooth(q, r["tau_act"], fresh, period, cutoff_hz)


def identify(paths: list[Path], cutoff_hz: float) -> Identified:
    runs = [load_run(p, cutoff_hz) for p in paths]
    parts = [run.rows() for run in runs]
    y, tau, joint = (np.concatenate([p[i] for p in parts]) for i in range(3))
    for j in (0, 1):
        n = int(np.sum(joint == j))
        if n < MIN_ROWS:
            raise LogError(f"{', '.join(map(str, paths))}: joint {j + 1} moved steadily in only {n} samples "
                           f"(at least {MIN_ROWS} needed): no excitation (run trajectory.kind: excitation)")
    result = fit(y, tau, joint, correlation_length(cutoff_hz, runs[0].period_s))
    if not result.condition <= MAX_CONDITION:
        raise LogError(f"{', '.join(map(str, paths))}: the regressor's condition number is "
                       f"{result.condition:.3g} (more than {MAX_CONDITION:g}): no excitation to identify the "
                       "arm from (run trajectory.kind: excitation)")
    return Identified(tuple(str(p) for p in paths), cutoff_hz, result)


def check_model(found: Identified) -> None:
    """LogError if the identified model would not load as a profile (not an arm, out of range)."""
    try:
        configs.from_mapping({"model": found.model()})
    except ConfigError as err:
        raise LogError(f"the identified model is no arm (the logs do not determine it): {err}") from None


def write_profile(found: Identified, out: Path) -> None:
    f = found.fit
    stds = ", ".join(f"{p} ±{s:.3g}" for p, s in zip(PARAMETERS, f.std, strict=True))
    day = datetime.date.today().isoformat()
    head = [f"# Identified by `hil identify` on {day} from: {', '.join(found.logs)}",
            f"# torque: {TORQUE}; zero-phase Gaussian smoothing, cutoff {found.cutoff_hz:g} Hz",
            f"# condition number {f.condition:.3g}; residual RMS {f.residual_rms_nm[0]:.3g} / "
            f"{f.residual_rms_nm[1]:.3g} N·m of {f.torque_rms_nm[0]:.3g} / {f.torque_rms_nm[1]:.3g} N·m "
            "RMS torque",
            f"# standard deviations: {stds}",
            "# Use: hil run --config THIS.yaml ...  (or copy the model section into your profile)"]
    out.write_text("\n".join(head) + "\n" + yaml.safe_dump({"model": found.model()}, sort_keys=False))


@dataclass(frozen=True)
class Validation:
    log: str
    rms_error_nm: tuple[float, float]
    rms_torque_nm: tuple[float, float]
    relative_error: float              # RMS error over RMS torque, both joints together
    t: np.ndarray
    measured: np.ndarray               # the rows' smoothed torque (n, 2), NaN where not used
    predicted: np.ndarray


def validate(found: Identified, path: Path) -> Validation:
    """The identified model's torque on a run it was not fitted on, on the same rows a fit uses."""
    run = load_run(path, found.cutoff_hz)
    pred = regressor(run.q[:, 1], run.v, run.a) @ found.fit.theta
    measured = np.where(run.use, run.tau, np.nan)
    predicted = np.where(run.use, pred, np.nan)
    err = measured - predicted
    rms = tuple(float(np.sqrt(np.nanmean(err[:, j] ** 2))) for j in (0, 1))
    ref = tuple(float(np.sqrt(np.nanmean(measured[:, j] ** 2))) for j in (0, 1))
    rel = float(np.sqrt(np.nansum(err ** 2) / np.nansum(measured ** 2)))
    return Validation(str(path), rms, ref, rel, np.arange(len(pred)) * run.period_s, measured, predicted)


def plot_validation(v: Validation, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(v.t, v.measured[:, j], lw=1.0, label="measured (torque actual, smoothed)")
        ax.plot(v.t, v.predicted[:, j], lw=0.8, label="identified model")
        ax.plot(v.t, v.measured[:, j] - v.predicted[:, j], lw=0.8, label="error")
        ax.set_ylabel(f"joint {j + 1} torque (N·m)")
        ax.set_title(f"joint {j + 1}: RMS error {v.rms_error_nm[j]:.3g} of {v.rms_torque_nm[j]:.3g} N·m",
                     fontsize=9)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"validation on {Path(v.log).name}: {100 * v.relative_error:.2f} % of the RMS torque")
    fig.savefig(out, dpi=110)


def run_identify(logs: list[Path], out: Path, cutoff_hz: float, validate_log: Path | None,
                 plot: Path | None) -> dict[str, Any]:
    """The command: fit, check, write the profile, validate; the result as a JSON-ready dict."""
    if not math.isfinite(cutoff_hz) or not 0.1 <= cutoff_hz <= 100.0:
        raise LogError(f"--cutoff-hz {cutoff_hz:g}: must be in [0.1, 100] Hz")
    for target in (out, plot):
        if target is not None:
            check_output(target, *logs, *([validate_log] if validate_log else []))
    found = identify(logs, cutoff_hz)
    check_model(found)
    write_profile(found, out)
    f = found.fit
    result: dict[str, Any] = {
        "torque": TORQUE, "logs": list(found.logs), "cutoff_hz": cutoff_hz, "profile": str(out),
        "parameters": {p: {"value": v, "std": s} for p, (v, s) in f.named().items()},
        "residual_rms_nm": list(f.residual_rms_nm), "torque_rms_nm": list(f.torque_rms_nm),
        "condition_number": f.condition, "rows": list(f.rows), "outliers": list(f.outliers),
        "validation": None}
    if validate_log is not None:
        v = validate(found, validate_log)
        target = plot or out.with_name(out.stem + "-validation.png")
        plot_validation(v, target)
        result["validation"] = {"log": v.log, "rms_error_nm": list(v.rms_error_nm),
                                "rms_torque_nm": list(v.rms_torque_nm), "relative_error": v.relative_error,
                                "plot": str(target)}
    return result


def format_identify(r: dict[str, Any]) -> str:
    lines = [f"identified from {', '.join(r['logs'])}", f"torque            {r['torque']}",
             f"filter            zero-phase Gaussian, cutoff {r['cutoff_hz']:g} Hz",
             f"equations used    j1 {r['rows'][0]}  j2 {r['rows'][1]}   (outliers dropped: "
             f"{r['outliers'][0]} / {r['outliers'][1]})",
             f"condition number  {r['condition_number']:.3g}  (weighted regressor, columns scaled to unit "
             "norm)",
             "parameter               value        std"]
    lines += [f"  {p:<18} {d['value']:>10.5g} {d['std']:>10.2g}" for p, d in r["parameters"].items()]
    res, rms = r["residual_rms_nm"], r["torque_rms_nm"]
    lines.append(f"residual RMS      j1 {res[0]:.4g}  j2 {res[1]:.4g} N·m   (RMS torque j1 {rms[0]:.4g}  j2 "
                 f"{rms[1]:.4g} N·m)")
    v = r["validation"]
    if v is not None:
        lines.append(f"validation        {v['log']}: RMS error j1 {v['rms_error_nm'][0]:.4g}  j2 "
                     f"{v['rms_error_nm'][1]:.4g} N·m = {100 * v['relative_error']:.2f} % of the RMS torque")
        lines.append(f"validation plot   {v['plot']}")
    lines.append(f"profile           {r['profile']}   (hil run --config {r['profile']} ...)")
    return "\n".join(lines)
