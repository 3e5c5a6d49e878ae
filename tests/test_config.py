"""configs/ (configs.load): config loading: defaults, profile, --set, and one-line errors naming
the key."""

from __future__ import annotations

import os
import random

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import configs
from configs import CONTROLLERS, ConfigError, get_dotted, parse_set, yaml12
from configs import load as load_config
from controller.base import Controller
from controller.factory import make_controller
from hil.cli import build_parser


def test_defaults_load_and_validate():
    c = load_config()
    assert c.loop.period_s == 0.001
    assert c.controller.kind == "dtsmnac"
    assert c.trajectory.kind == "ellipse"
    assert c.bus.interface == "sr800sim"


def test_set_overrides_nested_key_and_coerces_int_to_float():
    c = load_config(sets=["plant.payload_kg=2", "plant.scale.viscous=1.3", "controller.kind=pid"])
    assert c.plant.payload_kg == 2.0 and isinstance(c.plant.payload_kg, float)
    assert c.plant.scale.viscous == 1.3
    assert c.controller.kind == "pid"


def test_profile_file_then_set(tmp_path):
    profile = tmp_path / "p.yaml"
    profile.write_text("loop:\n  duration_s: 5\ntrajectory:\n  kind: eight\n")
    c = load_config(profile, ["loop.duration_s=7"])
    assert c.loop.duration_s == 7.0
    assert c.trajectory.kind == "eight"


@pytest.mark.parametrize(
    ("sets", "names"),
    [
        (["plant.payload_kgg=1"], "plant.payload_kgg"),
        (["plant.payload_kg=heavy"], "plant.payload_kg"),
        (["plant.payload_kg=-1"], "plant.payload_kg"),
        (["loop.pacing=fast"], "loop.pacing"),
        (["controller.kind=lqr"], "controller.kind"),
        (["trajectory.kind=circle"], "trajectory.kind"),
        (["loop.period_s=0"], "loop.period_s"),
        (["faults.drop_rate=2"], "faults.drop_rate"),
        (["plant=3"], "plant"),
        (["novalue"], "novalue"),
        (["protocol.nodes=[1,1]"], "protocol.nodes"),
        (["safety.torque_limit_nm=[1]"], "safety.torque_limit_nm"),
        (["plant.payload_kg=null"], "plant.payload_kg"),
        (["faults.silence_at_s=abc"], "faults.silence_at_s"),
        (["realtime.cpu=one"], "realtime.cpu"),
        (["safety.tracking_error_trip_rad=[0.02]"], "safety.tracking_error_trip_rad"),
        (["safety.tracking_error_trip_rad=[0.02, 0.02, 0.02]"], "safety.tracking_error_trip_rad"),
        (["safety.tracking_error_trip_rad=[0.02, 0]"], "safety.tracking_error_trip_rad"),
        (["safety.tracking_error_trip_rad=[-1, 1]"], "safety.tracking_error_trip_rad"),
        (["safety.tracking_error_trip_rad=0.02"], "safety.tracking_error_trip_rad"),
        (["safety.saturation_trip_s=-0.25"], "safety.saturation_trip_s"),
        (["safety.saturation_trip_s=.inf"], "safety.saturation_trip_s"),
        (["safety.saturation_trip_s=.nan"], "safety.saturation_trip_s"),
        (["safety.oscillation_window_s=-1"], "safety.oscillation_window_s"),
        (["safety.oscillation_window_s=0.0001"], "safety.oscillation_window_s"),
        (["safety.oscillation_torque_fraction=0"], "safety.oscillation_torque_fraction"),
        (["safety.oscillation_torque_fraction=1.01"], "safety.oscillation_torque_fraction"),
        (["safety.oscillation_reversals=1"], "safety.oscillation_reversals"),
        (["safety.oscillation_reversals=6.5"], "safety.oscillation_reversals"),
        (["safety.oscillation_reversals=1001"], "safety.oscillation_reversals"),
    ],
)
def test_bad_values_name_the_key(sets, names):
    with pytest.raises(ConfigError) as err:
        load_config(sets=sets)
    message = str(err.value)
    assert names in message and "\n" not in message


def test_an_immovable_payload_and_switched_off_tracking_bound_are_accepted():
    """`.inf` is YAML's infinity: a blocked arm for the saturation trip's test, a bound never reached."""
    c = load_config(sets=["plant.payload_kg=.inf", "safety.tracking_error_trip_rad=[.inf, 0.05]",
                          "safety.oscillation_torque_fraction=1"])
    assert c.plant.payload_kg == float("inf")
    assert c.safety.tracking_error_trip_rad == (float("inf"), 0.05)


def _yaml(x: float) -> str:
    return {"inf": ".inf", "-inf": "-.inf", "nan": ".nan"}.get(repr(x), repr(x))


def _accepted(key: str, value: float) -> bool:
    try:
        load_config(sets=[f"{key}={_yaml(value)}"])
    except ConfigError as err:
        assert key in str(err) and "\n" not in str(err)
        return False
    return True


ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@given(st.one_of(ANY_FLOAT, st.floats(-0.01, 0.01), st.floats(0.9, 1.1)))
def test_trip_windows_and_fraction_are_accepted_exactly_in_their_range(x):
    period, reversals = 0.001, 6
    finite_cycles = period <= x <= 1e6   # a bounded number of cycles
    assert _accepted("safety.saturation_trip_s", x) == finite_cycles
    # the window must also hold the six reversals (one per cycle at most): shorter ones are
    # refused naming both keys
    assert _accepted("safety.oscillation_window_s", x) == (finite_cycles and round(x / period) >= reversals)
    assert _accepted("safety.oscillation_torque_fraction", x) == (0 < x <= 1)


def test_exponent_notation_is_a_number():
    c = load_config(sets=["loop.period_s=1e-3", "plant.payload_kg=2E0"])
    assert c.loop.period_s == 0.001 and c.plant.payload_kg == 2.0


def test_exponent_notation_is_a_number_inside_lists_and_mappings_too(tmp_path):
    """YAML 1.1 (PyYAML) reads 1e-5 as a string; inside a free-form value the controller then
    refused `phi: [1e-4, 1e-4]` as "must be two numbers"."""
    profile = tmp_path / "p.yaml"
    profile.write_text("plant:\n  disturbance: [{joint: 1, amplitude_nm: 5e0, start_s: 1e-1}]\n")
    c = load_config(profile, ["controller.dtsmnac={phi: [1e-4, 2E-4], delta: [0, 1e-5]}"])
    assert c.controller.dtsmnac.phi == (1e-4, 2e-4)
    assert c.controller.dtsmnac.delta == (0, 1e-5)
    assert c.plant.disturbance[0].amplitude_nm == 5.0
    assert make_controller(c).params.phi == (1e-4, 2e-4)


@given(st.integers(-10**6, 10**6), st.integers(-300, 300), st.sampled_from("eE"))
@settings(max_examples=200)
def test_any_exponent_literal_reads_as_python_reads_it(mantissa, exponent, e):
    text = f"{mantissa}{e}{exponent:+d}" if exponent % 2 else f"{mantissa}{e}{exponent}"
    assert yaml12.load(text) == float(text)
    assert yaml12.load(f"[{text}]") == [float(text)]


def test_nullable_keys_take_null_or_their_type():
    c = load_config(sets=["faults.silence_at_s=2", "realtime.cpu=null"])
    assert c.faults.silence_at_s == 2.0
    assert c.realtime.cpu is None


def test_bad_yaml_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("loop: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


@given(st.text(max_size=40))
def test_parse_set_never_crashes_on_any_text(text):
    try:
        parsed = parse_set(text)
    except ConfigError as err:
        assert "\n" not in str(err)
        return
    assert isinstance(parsed, dict)


@given(st.text(max_size=30))
def test_load_config_rejects_or_accepts_any_set_cleanly(text):
    """Any value either loads as a number >= 0 or is refused with one line naming the key."""
    try:
        c = load_config(sets=[f"plant.payload_kg={text}"])
    except ConfigError as err:
        assert "plant.payload_kg" in str(err) and "\n" not in str(err)
    else:
        assert c.plant.payload_kg >= 0


def test_get_dotted_walks_nested_keys_and_defaults_where_one_is_missing():
    d = {"loop": {"period_s": 0.001, "pacing": None}, "joints": [1, 2]}
    assert get_dotted(d, "loop.period_s") == 0.001
    assert get_dotted(d, "loop.pacing", "unknown") is None  # present, even if null
    assert get_dotted(d, "loop.missing", "unknown") == "unknown"
    assert get_dotted(d, "joints.0", "unknown") == "unknown"  # not a mapping below
    assert get_dotted(None, "loop.period_s") is None  # a log without a config


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_every_registered_controller_kind_loads_builds_and_is_a_cli_choice(kind):
    c = load_config(sets=[f"controller.kind={kind}"])
    assert isinstance(make_controller(c), Controller)
    assert build_parser().parse_args(["run", "--controller", kind]).controller == kind


def test_an_unregistered_controller_kind_is_refused_everywhere():
    with pytest.raises(ConfigError, match="controller.kind"):
        load_config(sets=["controller.kind=lqr"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--controller", "lqr"])


# --- every key a type and a range (issue: nothing silently accepted) -----------------------

@pytest.mark.parametrize(
    ("item", "key"),
    [
        ("loop.duration_s=.inf", "loop.duration_s"),
        ("loop.period_s=5e-324", "loop.period_s"),
        ("loop.period_s=1e-9", "loop.period_s"),
        ("loop.startup_timeout_s=.inf", "loop.startup_timeout_s"),
        ("loop.startup_timeout_s=.nan", "loop.startup_timeout_s"),
        ("protocol.producer_heartbeat_ms=70000", "protocol.producer_heartbeat_ms"),
        ("protocol.producer_heartbeat_ms=-1", "protocol.producer_heartbeat_ms"),
        ("protocol.consumer_heartbeat_ms=65586", "protocol.consumer_heartbeat_ms"),
        ("protocol.abort_connection_option=99999", "protocol.abort_connection_option"),
        ("protocol.abort_connection_option=0", "protocol.abort_connection_option"),
        ("protocol.sync_id=-1", "protocol.sync_id"),
        ("protocol.sync_id=99999", "protocol.sync_id"),
        ("protocol.heartbeat_timeout_ms=-1", "protocol.heartbeat_timeout_ms"),
        ("protocol.master_node_id=1", "protocol.master_node_id"),
        ("protocol.tpdo1_base=0x7FF", "protocol.tpdo1_base"),
        ("protocol.sync_id=0x181", "protocol.tpdo1_base"),        # SYNC on drive 1's TPDO1
        ("plant.encoder_noise_counts=1e12", "plant.encoder_noise_counts"),
        ("plant.encoder_noise_counts=.nan", "plant.encoder_noise_counts"),
        ("plant.encoder_noise_counts=-1", "plant.encoder_noise_counts"),
        ("plant.payload_kg=1e308", "plant.payload_kg"),
        ("plant.substeps=1000000000", "plant.substeps"),
        ("controller.dtsmnac={neurons: 100000000}", "controller.dtsmnac.neurons"),
        ("safety.torque_limit_nm=[.inf, .inf]", "safety.torque_limit_nm[0]"),
        ("safety.torque_limit_nm=[101, 50]", "safety.torque_limit_nm[0]"),   # beyond the drive's 100 N·m
        ("safety.torque_slew_nm_per_cycle=[.inf, 1]", "safety.torque_slew_nm_per_cycle[0]"),
        ("safety.position_margin_rad=-10", "safety.position_margin_rad"),
        ("safety.absurd_speed_rad_s=.inf", "safety.absurd_speed_rad_s"),
        ("bus.bitrate=-1", "bus.bitrate"),
        ("faults.node=5", "faults.node"),
        ("faults.delay_us=.nan", "faults.delay_us"),
        ("joints=[{name: a}, {name: b}]", "joints[0].counts_per_rev"),
        ("plant.disturbance=[{joint: 1, amplitude_nm: 1, colour: red}]", "plant.disturbance[0].colour"),
    ],
)
def test_out_of_range_values_exit_2_naming_the_key(item, key):
    with pytest.raises(ConfigError) as err:
        load_config(sets=[item])
    assert f"'{key}'" in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_unknown_keys_anywhere_are_refused_with_the_nearest_key_as_a_hint(tmp_path):
    hint = r"'plant.payloadkg': unknown key \(did you mean plant.payload_kg\?\)"
    with pytest.raises(ConfigError, match=hint):
        load_config(sets=["plant.payloadkg=2"])
    joints = configs.to_dict(load_config())["joints"]
    joints[1]["colour"] = "red"
    profile = tmp_path / "p.yaml"
    profile.write_text(yaml.safe_dump({"joints": joints}))
    with pytest.raises(ConfigError, match=r"'joints\[1\].colour': unknown key"):
        load_config(profile)


def test_an_alias_bomb_and_a_recursive_alias_are_refused_quickly(tmp_path):
    levels = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("joints:\n  - extra: {" + ", ".join(levels) + "}\n")
    assert bomb.stat().st_size < 1000
    with pytest.raises(ConfigError, match="aliases are expanded"):
        load_config(bomb)
    loop = tmp_path / "loop.yaml"
    loop.write_text("joints: &j [*j]\n")
    with pytest.raises(ConfigError, match=r"--config .*loop.yaml"):
        load_config(loop)


def test_binary_and_non_utf8_files_are_refused_in_one_line(tmp_path):
    for name, data in (("latin1.yaml", "loop: {pacing: 'lockst\xe9p'}\n".encode("latin-1")),
                       ("random.yaml", bytes(random.Random(3).getrandbits(8) for _ in range(2000)))):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ConfigError) as err:
            load_config(path)
        assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_directory_or_fifo_as_config_is_refused_without_reading_it(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in (tmp_path, fifo):
        with pytest.raises(ConfigError, match="not a regular file"):
            load_config(path)


def test_the_typed_config_round_trips_through_its_plain_form():
    c = load_config(sets=["plant.disturbance=[{joint: 2, kind: sine, amplitude_nm: 3, freq_hz: 2}]",
                          "controller.dtsmnac={lambda: [30, 35]}"])
    plain = configs.to_dict(c)
    assert plain["controller"]["dtsmnac"]["lambda"] == [30.0, 35.0]
    assert plain["plant"]["disturbance"][0] == {"joint": 2, "amplitude_nm": 3.0, "kind": "sine",
                                                "start_s": 0.0, "duration_s": None, "freq_hz": 2.0}
    assert configs.from_mapping(plain) == c
    assert configs.override(c, {"plant.payload_kg": 4}).plant.payload_kg == 4.0
    assert configs.override(c, {"plant.payload_kg": 4}).controller == c.controller


def test_default_yaml_holds_every_key_of_the_schema_and_no_other():
    """Every field is required when the config is built, so default.yaml lists them all (the
    README promises it); and the defaults are where the values live, not in code."""
    plain = configs.defaults()
    assert configs.to_dict(configs.from_mapping({})) == plain
    assert plain["controller"]["dtsmnac"]["kd"] == [130.0, 130.0]


# The values hypothesis tries for any key: all kinds YAML can give.
ANY_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8)
KEYS = sorted(f"{section}.{key}" for section, body in configs.defaults().items() if isinstance(body, dict)
              for key in body)


@settings(max_examples=300)
@given(st.dictionaries(st.sampled_from(KEYS + ["joints", "nonsense.key"]), ANY_VALUE, max_size=4))
def test_random_configs_load_or_fail_in_one_line_naming_a_key(values):
    try:
        c = configs.from_mapping(_nest(values))
    except ConfigError as err:
        assert str(err).startswith("config key ") and "\n" not in str(err), str(err)
    else:
        assert configs.from_mapping(configs.to_dict(c)) == c


def _nest(values: dict) -> dict:
    out: dict = {}
    for dotted, value in values.items():
        node = out
        *parents, last = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return out
