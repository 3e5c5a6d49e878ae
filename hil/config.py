"""Run configuration: configs/default.yaml, overlaid by a profile file and `--set KEY=VALUE`.

Every key must exist in the defaults and keep its type, so a typo or a wrong value is
reported as one line naming the key (exit 2) instead of surfacing mid-run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from controller.factory import CONTROLLERS
from drivers import yamlconf

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"

# Keys whose value is a free-form structure, checked by their consumer rather than by type.
FREE_FORM = {"plant.disturbance", "plant.payload_change", "controller.dtsmnac", "joints"}
# Keys whose default is null, with the type a non-null value must have.
NULLABLE: dict[str, Any] = {
    "faults.silence_at_s": 0.0,
    "faults.drive_fault_at_s": 0.0,
    "faults.node": 0,
    "realtime.cpu": 0,
    "log.path": "",
}


class ConfigError(ValueError):
    """A bad config value or flag: its message is the one line the user sees."""


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"--config {path}: cannot read ({err.strerror})") from None
    try:
        data = yamlconf.load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"--config {path}:{where} is not valid YAML") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path}: top level must be a mapping of keys")
    return data


def _type_ok(default: Any, value: Any) -> bool:
    if value is None:
        return default is None
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, list):
        return isinstance(value, list)
    return isinstance(value, type(default))


def _describe(value: Any) -> str:
    return "null" if value is None else type(value).__name__.replace("str", "string")


def _merge(base: dict[str, Any], over: dict[str, Any], prefix: str) -> None:
    for key, value in over.items():
        dotted = f"{prefix}{key}"
        if not isinstance(key, str) or key not in base:
            raise ConfigError(f"config key {dotted!r}: unknown key")
        if not key:
            raise ConfigError(f"config key {dotted!r}: empty key")
        current = base[key]
        if isinstance(current, dict) and dotted not in FREE_FORM:
            if not isinstance(value, dict):
                raise ConfigError(f"config key {dotted!r}: expected a mapping, got {_describe(value)}")
            _merge(current, value, dotted + ".")
            continue
        expected = NULLABLE.get(dotted, current) if current is None else current
        if dotted in NULLABLE and value is None:
            expected = None
        if dotted not in FREE_FORM and not _type_ok(expected, value):
            raise ConfigError(
                f"config key {dotted!r}: expected {_describe(expected)}, got {value!r}"
            )
        if isinstance(current, float) and isinstance(value, int):
            value = float(value)
        base[key] = value


def parse_set(item: str) -> dict[str, Any]:
    """`a.b.c=VALUE` -> {'a': {'b': {'c': VALUE}}}, VALUE read as YAML (numbers, lists, null)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
    try:
        value = yamlconf.load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        raise ConfigError(f"--set {key!r}: value {raw!r} is not valid YAML") from None
    node: dict[str, Any] = {}
    root = node
    parts = key.split(".")
    for part in parts[:-1]:
        node[part] = {}
        node = node[part]
    node[parts[-1]] = value
    return root


def get_dotted(d: Any, dotted: str, default: Any = None) -> Any:
    """d["a"]["b"] for "a.b", or `default` where a part is missing: logs written by older
    versions may lack keys, and one lookup serves configs and inspect objects alike."""
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return default
        d = d[part]
    return d


def load_config(path: str | Path | None = None, sets: list[str] | tuple[str, ...] = ()) -> dict:
    """Defaults, then the profile file, then each `--set` in order; validated."""
    config = _read_yaml(DEFAULT_CONFIG)
    if path is not None:
        _merge(config, _read_yaml(Path(path)), "")
    for item in sets:
        _merge(config, parse_set(item), "")
    validate(config)
    return config


def _need(cond: bool, key: str, problem: str) -> None:
    if not cond:
        raise ConfigError(f"config key {key!r}: {problem}")


def validate(c: dict) -> None:
    """Semantic checks that types alone do not catch."""
    loop = c["loop"]
    _need(0 < loop["period_s"] <= 0.1, "loop.period_s", "must be in (0, 0.1] s")
    _need(loop["pacing"] in ("lockstep", "realtime"), "loop.pacing", "must be lockstep or realtime")
    _need(loop["duration_s"] > 0, "loop.duration_s", "must be > 0")
    _need(loop["missed_frames_trip"] >= 1, "loop.missed_frames_trip", "must be >= 1")
    _need(c["controller"]["kind"] in CONTROLLERS, "controller.kind",
          f"must be one of {', '.join(CONTROLLERS)}")
    _need(c["trajectory"]["kind"] in ("ellipse", "eight"), "trajectory.kind", "must be ellipse or eight")
    _need(c["trajectory"]["period_s"] > 0, "trajectory.period_s", "must be > 0")
    nodes = c["protocol"]["nodes"]
    _need(
        len(nodes) == 2 and all(isinstance(n, int) and 1 <= n <= 127 for n in nodes),
        "protocol.nodes",
        "must be two node ids in 1..127",
    )
    _need(len(set(nodes)) == 2, "protocol.nodes", "node ids must differ")
    joints = c["joints"]
    _need(isinstance(joints, list) and len(joints) == 2, "joints", "must list exactly two joints")
    for i, j in enumerate(joints):
        key = f"joints[{i}]"
        _need(isinstance(j, dict), key, "must be a mapping")
        for name in ("counts_per_rev", "gear_ratio", "rated_torque_nm"):
            v = j.get(name)
            _need(isinstance(v, (int, float)) and v > 0, f"{key}.{name}", "must be a number > 0")
        _need(j.get("direction") in (1, -1), f"{key}.direction", "must be 1 or -1")
        lim = j.get("position_limit_rad")
        _need(
            isinstance(lim, list) and len(lim) == 2 and lim[0] < lim[1],
            f"{key}.position_limit_rad",
            "must be [low, high] with low < high",
        )
    safety = c["safety"]
    for name in ("torque_limit_nm", "torque_slew_nm_per_cycle", "tracking_error_trip_rad"):
        v = safety[name]
        _need(
            len(v) == 2 and all(isinstance(x, (int, float)) and x > 0 for x in v),
            f"safety.{name}",
            "must be two numbers > 0",
        )
    for name in ("saturation_trip_s", "oscillation_window_s"):
        seconds = safety[name]  # counted in cycles: a finite number of them
        _need(seconds >= loop["period_s"] and math.isfinite(seconds / loop["period_s"]), f"safety.{name}",
              "must be a finite time >= loop.period_s")
    fraction = safety["oscillation_torque_fraction"]
    _need(0 < fraction <= 1, "safety.oscillation_torque_fraction", "must be in (0, 1]")
    window_cycles = round(safety["oscillation_window_s"] / loop["period_s"])  # as SafetyMonitor counts them
    _need(2 <= safety["oscillation_reversals"] <= window_cycles, "safety.oscillation_reversals",
          "must be >= 2 and at most the cycles in safety.oscillation_window_s")
    p = c["plant"]
    _need(p["payload_kg"] >= 0, "plant.payload_kg", "must be >= 0")
    for name, v in p["scale"].items():
        _need(v > 0, f"plant.scale.{name}", "must be > 0")
    _need(p["substeps"] >= 1, "plant.substeps", "must be >= 1")
    f = c["faults"]
    for name in ("drop_rate", "malformed_rate", "encoder_glitch_rate", "error_frame_rate"):
        _need(0.0 <= f[name] <= 1.0, f"faults.{name}", "must be in [0, 1]")
    _need(c["robot"]["l1_m"] > 0 and c["robot"]["l2_m"] > 0, "robot.l1_m", "link lengths must be > 0")
    _need(c["robot"]["elbow"] in (1, -1), "robot.elbow", "must be 1 or -1")
    _need(c["log"]["compression"] in ("zstd", "lz4", "none"), "log.compression", "must be zstd, lz4 or none")
