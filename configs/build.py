"""From YAML mappings to a checked `Config`, and back.

Mappings are laid over the defaults key by key (a key that is not in the defaults is an
error, with the nearest known key as a hint); then every value is converted to its field's
type and checked against its range; then the relations between keys are checked. Each
failure is a `ConfigError` whose message is the one line the user sees.
"""

from __future__ import annotations

import difflib
import math
import reprlib
import types
import typing
from dataclasses import MISSING, fields, is_dataclass
from functools import cache
from typing import Any

from configs.model import mass_matrix_problem
from configs.pdo import RPDO_ROLES, TPDO_ROLES, layout_problem
from configs.schema import MIN_JERK_PEAK_ACCEL, MIN_JERK_PEAK_SPEED, Check, Config


class ConfigError(ValueError):
    """A bad config value or flag: its message is the one line the user sees."""


_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxdict, _SHORT.maxlist, _SHORT.maxstring, _SHORT.maxother = 3, 4, 4, 40, 40
SHORT_CHARS = 80


def short(value: Any) -> str:
    """A repr of outside input for an error line, at most SHORT_CHARS long and made in time
    bounded whatever the value: a label is never built from a whole value (an alias bomb
    expands to gigabytes, a key may be a megabyte long)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"<a {value.bit_length()}-bit integer>"   # repr of a huge int is quadratic
    text = _SHORT.repr(value)
    return text if len(text) <= SHORT_CHARS else text[:SHORT_CHARS - 3] + "..."


def fail(key: str, problem: str) -> typing.NoReturn:
    raise ConfigError(f"config key {short(key)}: {problem}")


def _unknown(key: str, name: str, known: typing.Iterable[str]) -> typing.NoReturn:
    near = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean {key.rpartition('.')[0] + '.' if '.' in key else ''}{near[0]}?)" if near else ""
    fail(key, "unknown key" + hint)


def merge(base: dict[str, Any], over: Any, prefix: str = "") -> None:
    """Lay `over` onto `base` in place: mappings merge key by key, anything else replaces."""
    if not isinstance(over, dict):
        fail(prefix.rstrip(".") or "(top level)", f"expected a mapping, got {describe(over)}")
    for key, value in over.items():
        dotted = f"{prefix}{key}"
        if not isinstance(key, str) or key not in base:
            _unknown(dotted, str(key), base)
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                fail(dotted, f"expected a mapping, got {describe(value)}")
            merge(base[key], value, dotted + ".")
        else:
            base[key] = value


def describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, (bool, int, float, str)):
        return short(value)
    return type(value).__name__.replace("dict", "a mapping").replace("list", "a list")


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def yaml_key(f: Any) -> str:
    check = f.metadata.get("check")
    return check.key if check is not None and check.key else f.name


def build(cls: type, data: Any, key: str = "") -> Any:
    """An instance of the dataclass `cls` from the mapping `data`, every field converted."""
    if not isinstance(data, dict):
        fail(key or "(top level)", f"expected a mapping, got {describe(data)}")
    prefix = f"{key}." if key else ""
    names = {yaml_key(f): f for f in fields(cls)}
    for name in data:
        if name not in names:
            _unknown(prefix + str(name), str(name), names)
    values = {}
    for name, f in names.items():
        if name not in data:
            if f.default is not MISSING:
                continue
            fail(prefix + name, "missing")
        values[f.name] = convert(_hints(cls)[f.name], data[name], prefix + name, f.metadata.get("check"))
    return cls(**values)


def convert(tp: Any, value: Any, key: str, check: Check | None) -> Any:
    """`value` as type `tp` (float, int, bool, str, a dataclass, tuple[...] or X | None)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(tp)):
            return None
        for option in options:
            if _plain_match(option, value):
                return convert(option, value, key, check)
        return convert(options[0], value, key, check)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            fail(key, f"expected a list{_list_form(key, args, value)}, got {describe(value)}")
        if args[-1] is not Ellipsis and len(value) != len(args):
            fail(key, f"expected {len(args)} values, got {len(value)}")
        item_type = args[0]
        return tuple(convert(item_type, v, f"{key}[{i}]", check) for i, v in enumerate(value))
    if is_dataclass(tp):
        return build(tp, value, key)
    if tp is float:
        if not _is_number(value):
            fail(key, f"expected a number, got {describe(value)}")
        return _in_range(float(value), key, check)
    if tp is int:
        if not (isinstance(value, int) and not isinstance(value, bool)):
            fail(key, f"expected an integer, got {describe(value)}")
        return _in_range(value, key, check)
    if tp is bool:
        if not isinstance(value, bool):
            fail(key, f"expected true or false, got {describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(key, f"expected a string, got {describe(value)}")
        if check is not None and check.choices and value not in check.choices:
            fail(key, f"must be {check.describe()}, got {short(value)}")
        return value
    raise TypeError(f"{key}: no conversion for {tp!r}")  # a schema bug, not a user error


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _plain_match(tp: Any, value: Any) -> bool:
    if tp is float:
        return _is_number(value)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(tp, type) and isinstance(value, tp)


def _in_range(x: float, key: str, check: Check | None) -> Any:
    if check is None:
        return x
    if check.choices:
        if x not in check.choices:
            fail(key, f"must be {check.describe()}, got {short(x)}")
        return x
    if x == math.inf and check.inf_ok:
        return x
    low_ok = x > check.lo if check.lo_open else x >= check.lo
    if not (math.isfinite(x) and low_ok and x <= check.hi):
        fail(key, f"must be {check.describe()}, got {short(x)}")
    return x


def to_dict(obj: Any) -> Any:
    """The plain YAML/JSON form of a config (or any part of one): mappings, lists, scalars."""
    if is_dataclass(obj):
        return {yaml_key(f): to_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def check_relations(c: Config) -> None:
    """What no single key's range says: ids that collide, windows against the period, a clamp
    beyond what the drive can give."""
    period = c.loop.period_s
    for name in ("saturation_trip_s", "oscillation_window_s"):
        if getattr(c.safety, name) < period:
            fail(f"safety.{name}", "must be a finite time >= loop.period_s")
    window_cycles = round(c.safety.oscillation_window_s / period)   # as SafetyMonitor counts them
    if c.safety.oscillation_reversals > window_cycles:
        fail("safety.oscillation_reversals",
             "must be >= 2 and at most the cycles in safety.oscillation_window_s")
    proto = c.protocol
    if proto.nodes[0] == proto.nodes[1]:
        fail("protocol.nodes", "node ids must differ")
    if proto.master_node_id in proto.nodes:
        fail("protocol.master_node_id", f"{proto.master_node_id} is also a drive's node id (protocol.nodes)")
    if proto.master_heartbeat_ms >= proto.consumer_heartbeat_ms:
        fail("protocol.master_heartbeat_ms", "must be shorter than protocol.consumer_heartbeat_ms, "
             "or the drives see the master as lost between two of its heartbeats")
    if proto.heartbeat_timeout_ms <= proto.producer_heartbeat_ms:
        fail("protocol.heartbeat_timeout_ms", "must be longer than protocol.producer_heartbeat_ms")
    _check_ids(c)
    if c.log.writer == "inline" and c.loop.pacing != "lockstep":
        fail("log.writer", "inline needs loop.pacing lockstep: with a deadline the writer must "
             "not run on the loop's thread")
    for key, roles, rx in (("tpdo1_map", TPDO_ROLES, False), ("rpdo1_map", RPDO_ROLES, True)):
        problem = layout_problem(getattr(proto, key), roles, rx)
        if problem is not None:
            fail(f"protocol.{key}", problem)
    for i, j in enumerate(c.joints):
        low, high = j.position_limit_rad
        if low >= high:
            fail(f"joints[{i}].position_limit_rad", "must be [low, high] with low < high")
        drive_max = j.rated_torque_nm * j.max_torque_permille / 1000.0
        if c.safety.torque_limit_nm[i] > drive_max * (1 + 1e-9):
            fail(f"safety.torque_limit_nm[{i}]", f"{c.safety.torque_limit_nm[i]:g} N·m is beyond what drive "
                 f"{j.name} can give ({drive_max:g} N·m = joints[{i}].rated_torque_nm × max_torque_permille)")
    if c.faults.node is not None and c.faults.node not in proto.nodes:
        fail("faults.node", f"must be null or one of protocol.nodes {list(proto.nodes)}")
    q0, stops = c.plant.q0_rad, c.plant.hard_stop_rad
    if abs(q0[0]) > stops[0] or abs(q0[1]) > stops[1]:
        fail("plant.q0_rad", "must lie within plant.hard_stop_rad")
    for i, d in enumerate(c.plant.disturbance):
        if d.kind == "sine" and d.freq_hz <= 0.0:
            fail(f"plant.disturbance[{i}].freq_hz", "must be > 0 for a sine")
    problem = mass_matrix_problem(c.model, c.joints[1].position_limit_rad)
    if problem is not None:
        fail("model", problem)
    if c.trajectory.kind == "pick_place":
        _check_pick_place(c)
    if c.trajectory.kind == "excitation":
        _check_excitation(c)


def _check_excitation(c: Config) -> None:
    """Each joint's swing within its position limits (less the safety margin) and its speed limit."""
    ex, key, margin = c.trajectory.excitation, "trajectory.excitation", c.safety.position_margin_rad
    for i, j in enumerate(c.joints):
        low, high = j.position_limit_rad
        lo, hi = ex.centre_rad[i] - ex.amplitude_rad[i], ex.centre_rad[i] + ex.amplitude_rad[i]
        if lo < low + margin or hi > high - margin:
            fail(f"{key}.amplitude_rad[{i}]", f"joint {i + 1} would swing over [{lo:g}, {hi:g}] rad, beyond "
                 f"joints[{i}].position_limit_rad less safety.position_margin_rad ([{low + margin:g}, "
                 f"{high - margin:g}]): move centre_rad[{i}] or lower the amplitude")
        if ex.max_speed_rad_s[i] > j.speed_limit_rad_s:
            fail(f"{key}.max_speed_rad_s[{i}]", f"{ex.max_speed_rad_s[i]:g} rad/s is beyond "
                 f"joints[{i}].speed_limit_rad_s ({j.speed_limit_rad_s:g})")


def _check_pick_place(c: Config) -> None:
    """Both places and the line between them within reach, the gripper acting inside the dwell,
    and a lap slow enough that the minimum-jerk moves keep their speed and acceleration limits."""
    pp, key = c.trajectory.pick_place, "trajectory.pick_place"
    if pp.grip_s >= pp.dwell_s:
        fail(f"{key}.grip_s", f"must be shorter than {key}.dwell_s ({pp.dwell_s:g} s): the gripper "
             "acts while the arm stands still")
    (ax, ay), (bx, by) = pp.pick_m, pp.place_m
    dx, dy = bx - ax, by - ay
    distance = math.hypot(dx, dy)
    if distance == 0.0:
        fail(f"{key}.place_m", f"must differ from {key}.pick_m")
    inner, outer = abs(c.robot.l1_m - c.robot.l2_m), c.robot.l1_m + c.robot.l2_m
    for name, (x, y) in (("pick_m", pp.pick_m), ("place_m", pp.place_m)):
        if not inner <= math.hypot(x, y) <= outer:
            fail(f"{key}.{name}", f"({x:g}, {y:g}) m is out of reach: the arm reaches {inner:g} to "
                 f"{outer:g} m from its base (robot.l1_m, robot.l2_m)")
    u = min(max(-(ax * dx + ay * dy) / distance / distance, 0.0), 1.0)   # the point nearest the base
    if math.hypot(ax + u * dx, ay + u * dy) < inner:
        fail(f"{key}.place_m", f"the line from pick_m passes within {inner:g} m of the base, out of reach")
    move_min = max(MIN_JERK_PEAK_SPEED * distance / pp.max_speed_m_s,
                   math.sqrt(MIN_JERK_PEAK_ACCEL * distance / pp.max_accel_m_s2))
    lap_min = 2.0 * (move_min + pp.dwell_s)
    if c.trajectory.period_s < lap_min * (1.0 - 1e-12) or c.trajectory.move_s() <= 0.0:
        fail("trajectory.period_s", f"must be at least {lap_min:.4g} s for pick_place: its {distance:g} m "
             f"moves would exceed {key}.max_speed_m_s {pp.max_speed_m_s:g} or max_accel_m_s2 "
             f"{pp.max_accel_m_s2:g} (got {c.trajectory.period_s:g} s)")


def _check_ids(c: Config) -> None:
    """Every COB-ID the bridge or a drive sends fits 11 bits and means one thing."""
    proto = c.protocol
    owners: dict[int, str] = {0: "NMT"}
    wanted = [(proto.sync_id, "protocol.sync_id", "SYNC"),
              (proto.heartbeat_base + proto.master_node_id, "protocol.master_node_id", "master heartbeat")]
    for node in proto.nodes:
        for base in ("tpdo1_base", "rpdo1_base", "emcy_base", "sdo_response_base", "sdo_request_base",
                     "heartbeat_base"):
            wanted.append((getattr(proto, base) + node, f"protocol.{base}", f"{base[:-5]} of node {node}"))
    for cob, key, what in wanted:
        if cob > 0x7FF:
            fail(key, f"{what} would be COB-ID 0x{cob:X}, beyond 11 bits (0x7FF)")
        if cob in owners:
            fail(key, f"{what} would be COB-ID 0x{cob:03X}, already the {owners[cob]}")
        owners[cob] = what


def _list_form(key: str, args: tuple, value: Any) -> str:
    """How a list for `key` is written: a pair is per joint ([j1, j2]), or a point's x, y where
    the key is in metres; a scalar given for it is shown as the pair it might have meant."""
    if len(args) != 2 or args[-1] is Ellipsis:
        return " such as [a, b, ...]"
    names = "[x, y]" if key.endswith("_m") else "[j1, j2]"
    number = isinstance(value, int | float) and not isinstance(value, bool)
    example = f", e.g. [{value}, {value}]" if number else ""
    return f" {names}{example}"
