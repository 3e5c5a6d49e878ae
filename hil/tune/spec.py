"""A tune spec (YAML): which controllers, over which parameters, on which scenarios.

    base: {loop.duration_s: 12}                  # every run (dotted keys, as --set)
    trials: 48                                   # per controller: the same budget for all
    batch: 4                                     # trials asked of the sampler at once
    seed: 0                                      # of each controller's TPE sampler
    metric: rms_cartesian_error_last_lap_m       # minimised: its mean over the training scenarios
    penalty: 1.0e-3                              # a run that fails or lacks the metric scores this
    train: {nominal: {}, noisy: {plant.encoder_noise_counts: 1, faults.seed: 1}}
    heldout: {eight: {trajectory.kind: eight}}   # never seen while tuning
    controllers:
      pid:
        set: {controller.kind: pid}              # what makes the controller
        space: {controller.pid.bandwidth_hz: {low: 3, high: 30, log: true}}
        start: {controller.pid.bandwidth_hz: 8.98}   # optional: trial 0 (counts in the budget)

A key whose config value is a list (per joint gains) takes one value for every joint. The
spec is checked whole before anything runs: every scenario × controller at both ends of
its space goes through `configs.load`, so a typo is one line and exit 2.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import configs
from configs import ConfigError
from configs.build import short
from hil.sweep.spec import FIXED, MAX_POINTS, SpecError, number, read_spec, set_text

TOP_KEYS = ("base", "trials", "batch", "seed", "metric", "penalty", "train", "heldout", "controllers")
STUDY_KEYS = ("set", "space", "start")
PARAM_KEYS = ("low", "high", "log")
DEFAULT_METRIC = "rms_cartesian_error_last_lap_m"
DEFAULT_PENALTY_M = 1e-3
DEFAULT_BATCH = 4
# Minimised metrics (docs/logs.md): errors and efforts; `[i]` picks a joint of a per-joint one.
METRICS = ("rms_cartesian_error_last_lap_m", "rms_cartesian_error_m", "max_cartesian_error_m",
           "iae_cartesian_error_m_s", "ise_cartesian_error_m2_s")
JOINT_METRICS = ("rms_joint_error_rad", "max_joint_error_rad", "iae_joint_error_rad_s",
                 "ise_joint_error_rad2_s", "max_abs_torque_nm", "torque_at_clamp_share",
                 "control_energy_nm2_s", "torque_total_variation_nm_per_s")
JOINTS = 2


@dataclass(frozen=True)
class Param:
    """One searched key: a float in [low, high], on a log scale if `log`; `joints` > 0 when
    the config value is a list, which then gets that many copies of it."""

    key: str
    low: float
    high: float
    log: bool
    joints: int

    def value(self, x: float) -> Any:
        return [x] * self.joints if self.joints else x


@dataclass(frozen=True)
class Study:
    name: str
    sets: dict[str, Any]
    space: tuple[Param, ...]
    start: dict[str, float] | None


@dataclass(frozen=True)
class TuneSpec:
    base: dict[str, Any]
    trials: int
    batch: int
    seed: int
    metric: str
    penalty: float
    train: dict[str, dict[str, Any]]
    heldout: dict[str, dict[str, Any]]
    studies: tuple[Study, ...]

    def sets(self, study: Study, scenario: dict[str, Any], params: dict[str, float]) -> tuple[str, ...]:
        """The `--set`s of one run: base, the scenario, the controller, its parameters."""
        by_key = {p.key: p for p in study.space}
        items = [*self.base.items(), *scenario.items(), *study.sets.items(),
                 *((k, by_key[k].value(v)) for k, v in params.items())]
        return tuple(set_text(k, v) for k, v in items)


def _whole(value: Any, where: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SpecError(f"spec: {where}: expected a whole number >= {low}")
    return value


def _keys(value: Any, where: str, seed_ok: bool = False) -> dict[str, Any]:
    """A mapping of dotted config keys, none of which a tune fixes itself."""
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) and k for k in value):
        raise SpecError(f"spec: {where}: expected a mapping of dotted config keys")
    for key in value:
        if any(key == f or key.startswith(f + ".") for f in FIXED):
            raise SpecError(f"spec: {where}: {key} cannot be set (a tune runs lockstep on the "
                            "embedded emulator and logs where it chooses)")
        if key == "faults.seed" and not seed_ok:
            raise SpecError(f"spec: {where}: faults.seed belongs to a scenario")
    return value


def _scenarios(value: Any, where: str) -> dict[str, dict[str, Any]]:
    if not isinstance(value, dict) or not value or not all(isinstance(k, str) and k for k in value):
        raise SpecError(f"spec: {where}: expected a mapping of scenario names to {{KEY: VALUE}}")
    return {name: _keys(keys, f"{where}.{name}", seed_ok=True) for name, keys in value.items()}


def _param(key: str, value: Any, where: str) -> Param:
    if not isinstance(value, dict) or set(value) - set(PARAM_KEYS) or not {"low", "high"} <= set(value):
        raise SpecError(f"spec: {where}: expected {{low: A, high: B, log: true|false}}")
    low, high = number(value["low"], f"{where}.low"), number(value["high"], f"{where}.high")
    log = value.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"spec: {where}.log: expected true or false")
    if not low < high or (log and low <= 0):
        raise SpecError(f"spec: {where}: expected low < high" + (" and low > 0 (log)" if log else ""))
    default = configs.get_dotted(configs.defaults(), key, None)
    if default is None or isinstance(default, dict):
        raise SpecError(f"spec: {where}: {key} is not a numeric config key{_did_you_mean(key)}")
    return Param(key, low, high, log, len(default) if isinstance(default, list) else 0)


def _did_you_mean(key: str) -> str:
    """ " (did you mean K?)" for the numeric config key nearest a misspelled one, as --set says."""
    def leaves(d: dict, prefix: str) -> list[str]:
        return [k for name, v in d.items() for k in (leaves(v, f"{prefix}{name}.") if isinstance(v, dict)
                                                     else [f"{prefix}{name}"] if _numeric(v) else [])]

    near = difflib.get_close_matches(key, leaves(configs.defaults(), ""), n=1)
    return f" (did you mean {near[0]}?)" if near else ""


def _numeric(value: Any) -> bool:
    items = value if isinstance(value, list) else [value]
    return bool(items) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in items)


def _study(name: str, value: Any) -> Study:
    where = f"controllers.{name}"
    if not isinstance(value, dict) or set(value) - set(STUDY_KEYS) or "space" not in value:
        raise SpecError(f"spec: {where}: expected {{set: {{KEY: VALUE}}, space: {{KEY: RANGE}}, start: ...}}")
    sets = _keys(value.get("set"), f"{where}.set")
    space = _keys(value["space"], f"{where}.space")
    if not space:
        raise SpecError(f"spec: {where}.space: expected at least one key")
    if set(space) & set(sets):
        raise SpecError(f"spec: {where}: {sorted(set(space) & set(sets))[0]} is both set and searched")
    params = tuple(_param(k, v, f"{where}.space.{k}") for k, v in space.items())
    start = value.get("start")
    if start is not None:
        if not isinstance(start, dict) or set(start) != set(space):
            raise SpecError(f"spec: {where}.start: expected a value for each key of its space")
        start = {p.key: number(start[p.key], f"{where}.start.{p.key}") for p in params}
        outside = [p.key for p in params if not p.low <= start[p.key] <= p.high]
        if outside:
            raise SpecError(f"spec: {where}.start: {outside[0]} is outside its space")
    return Study(name, sets, params, start)


def _metric(value: Any) -> str:
    if isinstance(value, str):
        name, _, joint = value.partition("[")
        if value in METRICS or (name in JOINT_METRICS and joint in {f"{i}]" for i in range(JOINTS)}):
            return value
    raise SpecError(f"spec: metric: expected one of {', '.join(METRICS)} or a joint's "
                    f"NAME[i] of {', '.join(JOINT_METRICS)}")


def parse(spec: Any) -> TuneSpec:
    """A TuneSpec from parsed YAML, every run it implies checked by configs.load."""
    if not isinstance(spec, dict):
        raise SpecError(f"spec: top level must be a mapping ({', '.join(TOP_KEYS)})")
    unknown = [str(k) for k in spec if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"spec: unknown key {short(unknown[0])} (expected {', '.join(TOP_KEYS)})")
    missing = [k for k in ("trials", "train", "heldout", "controllers") if k not in spec]
    if missing:
        raise SpecError(f"spec: {missing[0]} is missing")
    controllers = spec["controllers"]
    if not isinstance(controllers, dict) or not controllers or not all(isinstance(k, str) and k
                                                                       for k in controllers):
        raise SpecError("spec: controllers: expected a mapping of names to {set, space, start}")
    penalty = number(spec.get("penalty", DEFAULT_PENALTY_M), "penalty")
    if penalty <= 0:
        raise SpecError("spec: penalty: expected a number > 0")
    tune = TuneSpec(
        base=_keys(spec.get("base"), "base"), trials=_whole(spec["trials"], "trials", 1),
        batch=_whole(spec.get("batch", DEFAULT_BATCH), "batch", 1),
        seed=_whole(spec.get("seed", 0), "seed", 0),
        metric=_metric(spec.get("metric", DEFAULT_METRIC)), penalty=penalty,
        train=_scenarios(spec["train"], "train"), heldout=_scenarios(spec["heldout"], "heldout"),
        studies=tuple(_study(name, value) for name, value in controllers.items()))
    twice = sorted(set(tune.train) & set(tune.heldout))
    if twice:
        raise SpecError(f"spec: scenario {short(twice[0])} is both a training and a held-out scenario")
    _check_runs(tune, "trials")
    _validate(tune)
    return tune


def runs_of(tune: TuneSpec) -> int:
    """Every run of a tune: each controller's trials on every training scenario, and its
    best and its defaults on every held-out one."""
    return len(tune.studies) * (tune.trials * len(tune.train) + 2 * len(tune.heldout))


def _check_runs(tune: TuneSpec, key: str) -> None:
    """A tune's runs are a study's points: at most MAX_POINTS, as for a sweep."""
    runs = runs_of(tune)
    if runs > MAX_POINTS:
        raise SpecError(f"spec: {key}: {runs} runs ({len(tune.studies)} controllers × ({tune.trials} "
                        f"trials × {len(tune.train)} train + 2 × {len(tune.heldout)} heldout)), more than "
                        f"the {MAX_POINTS} a tune may have")


def _validate(tune: TuneSpec) -> None:
    """configs.load on each scenario × controller at the low and the high end of its space."""
    for study in tune.studies:
        for phase, scenarios in (("train", tune.train), ("heldout", tune.heldout)):
            for name, keys in scenarios.items():
                for end in ("low", "high"):
                    params = {p.key: getattr(p, end) for p in study.space}
                    try:
                        configs.load(None, list(tune.sets(study, keys, params)))
                    except ConfigError as err:
                        raise SpecError(f"spec: {study.name} on {phase}.{name}: {err}") from None


def with_trials(tune: TuneSpec, trials: int) -> TuneSpec:
    """The spec with another budget (`--trials`), still the same for every controller."""
    tune = TuneSpec(**{**tune.__dict__, "trials": _whole(trials, "--trials", 1)})
    _check_runs(tune, "--trials")
    return tune


def load_tune_spec(path: str | Path) -> TuneSpec:
    return parse(read_spec(path))
