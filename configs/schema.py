"""The run configuration as types: one frozen dataclass per section of configs/default.yaml.

The values live in default.yaml and nowhere else (the fields here have no defaults, but for
the optional keys of list entries such as a disturbance); this module says what each key
is and which values it may take. `num(...)` and `choice(...)` put the range on the field,
where configs/build.py checks it, so every key is checked the same way and a bad one is
reported as one line naming it. Ranges are what the drive or the machine allows: CAN ids fit
11 bits, object values fit their CANopen type, times and counts are finite and bounded so
that no value can make a run hang or allocate without limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

# Controller kinds: kind -> (module, class). The one list: the CLI's `--controller` choices,
# the check of `controller.kind` and controller.factory read it. Names, not imports, so the
# config layer stays below controller/ and only the controller a run uses gets imported.
CONTROLLERS: dict[str, tuple[str, str]] = {
    "dtsmnac": ("controller.dtsmnac", "DTSMNAC"),
    "pid": ("controller.pid", "PID"),
    "pid_ff": ("controller.pid_ff", "PIDFeedforward"),
    "computed_torque": ("controller.computed_torque", "ComputedTorque"),
}

U16 = 0xFFFF
U32 = 0xFFFFFFFF
CAN_ID_MAX = 0x7FF


@dataclass(frozen=True)
class Check:
    """What a key (or each element of a pair or list) may hold."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False       # lo itself excluded
    inf_ok: bool = False        # +inf allowed beside [lo, hi] (a bound switched off)
    choices: tuple[Any, ...] = ()
    key: str = ""               # the YAML key where it differs from the field name

    def describe(self) -> str:
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        low = "(" if self.lo_open else "["
        text = f"in {low}{self.lo:g}, {self.hi:g}]"
        return text + " or .inf" if self.inf_ok else text


def num(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, inf_ok: bool = False,
        key: str = "") -> Any:
    """A number (or pair, or list of them) within [lo, hi]; finite unless inf_ok."""
    return field(metadata={"check": Check(lo, hi, lo_open, inf_ok, key=key)})


def choice(*choices: Any) -> Any:
    return field(metadata={"check": Check(choices=choices)})


def _pos(hi: float = 1e6, *, inf_ok: bool = False) -> Any:
    return num(0.0, hi, lo_open=True, inf_ok=inf_ok)


# --- sections --------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    # 0x1006 in whole µs; below ~0.5 ms a 1 Mbit/s bus cannot carry a cycle's frames (overruns)
    period_s: float = num(1e-5, 0.1)
    pacing: str = choice("lockstep", "realtime")
    duration_s: float = _pos(1e6)
    recv_timeout_s: float = _pos(1.0)
    missed_frames_trip: int = num(1, 10_000)
    overruns_trip: int = num(1, 2**31 - 1)
    spin_us: float = num(0.0, 100_000.0)
    startup_timeout_s: float = _pos(600.0)
    stop_ramp_cycles: int = num(0, 100_000)
    progress: bool = field()


@dataclass(frozen=True)
class RealtimeConfig:
    sched_fifo: bool = field()
    priority: int = num(1, 99)
    mlockall: bool = field()
    cpu: int | None = num(0, 4095)
    gc_freeze: bool = field()
    require: bool = field()


@dataclass(frozen=True)
class BusConfig:
    interface: str = field()
    channel: str | int = field()
    bitrate: int = num(10_000, 8_000_000)


@dataclass(frozen=True)
class ProtocolConfig:
    nodes: tuple[int, int] = num(1, 127)
    master_node_id: int = num(1, 127)
    sync_id: int = num(1, CAN_ID_MAX)
    sync_counter: bool = field()
    tpdo1_base: int = num(0, CAN_ID_MAX)
    rpdo1_base: int = num(0, CAN_ID_MAX)
    emcy_base: int = num(0, CAN_ID_MAX)
    sdo_response_base: int = num(0, CAN_ID_MAX)
    sdo_request_base: int = num(0, CAN_ID_MAX)
    heartbeat_base: int = num(0, CAN_ID_MAX)
    producer_heartbeat_ms: int = num(0, U16)      # 0x1017, UNSIGNED16; 0 = none (then heartbeat_lost)
    consumer_heartbeat_ms: int = num(1, U16)      # 0x1016:1 bits 0-15
    master_heartbeat_ms: int = num(1, U16)
    heartbeat_timeout_ms: int = num(1, 2**31 - 1)
    rpdo_loss_syncs: int = num(1, U16)
    abort_connection_option: int = choice(1, 2, 3)  # 0 (keep torque) is refused on purpose
    pdo_mapping: str = choice("write", "check")      # write 0x1400/0x1600/0x1800/0x1A00, or only read back
    tpdo1_map: tuple[int, ...] = num(0, U32)         # 0x1A00:1.. entries (configs/pdo.py checks them)
    rpdo1_map: tuple[int, ...] = num(0, U32)         # 0x1600:1.. entries
    dcf: tuple[str | None, str | None] = field()     # a DCF per node (drivers/dcf.py checks it)


@dataclass(frozen=True)
class JointConfig:
    name: str = field()
    counts_per_rev: int = num(1, 2**31 - 1)
    gear_ratio: float = _pos(1e5)
    direction: int = choice(1, -1)
    zero_offset_counts: int = num(-(2**31), 2**31 - 1)  # 0x6064 is INTEGER32
    rated_torque_nm: float = _pos(4.29e6)               # 0x6076 in mN·m, UNSIGNED32
    max_torque_permille: int = num(1, U16)              # 0x6072, UNSIGNED16
    position_limit_rad: tuple[float, float] = num(-100.0, 100.0)
    speed_limit_rad_s: float = _pos(1e3)


@dataclass(frozen=True)
class RobotConfig:
    l1_m: float = _pos(10.0)
    l2_m: float = _pos(10.0)
    elbow: int = choice(1, -1)


@dataclass(frozen=True)
class SafetyConfig:
    torque_limit_nm: tuple[float, float] = _pos()
    torque_slew_nm_per_cycle: tuple[float, float] = _pos()
    position_margin_rad: float = num(0.0, 10.0)
    absurd_speed_rad_s: float = _pos(1e4)
    max_accel_rad_s2: tuple[float, float] = _pos(1e7)
    encoder_gate_counts: float = num(0.0, 1e9)
    tracking_error_trip_rad: tuple[float, float] = _pos(100.0, inf_ok=True)
    saturation_trip_s: float = _pos(1e6)
    oscillation_torque_fraction: float = num(0.0, 1.0, lo_open=True)
    oscillation_reversals: int = num(2, 1_000_000)
    oscillation_window_s: float = _pos(1e6)


# Peaks of the minimum-jerk profile s(u) = 10u³ − 15u⁴ + 6u⁵ over a move of length D in time
# T: speed 15/8 · D/T (at u = ½), acceleration 10/√3 · D/T² (at u = ½ ∓ √3/6).
MIN_JERK_PEAK_SPEED = 15.0 / 8.0
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class PickPlaceConfig:
    """`trajectory.kind: pick_place`: straight minimum-jerk moves between two places (m), a
    dwell at each; the plant grips the part grip_s after each arrival (numeric/pick_place.py)."""

    pick_m: tuple[float, float] = num(-20.0, 20.0)
    place_m: tuple[float, float] = num(-20.0, 20.0)
    dwell_s: float = _pos(1e4)
    grip_s: float = num(0.0, 1e4)               # < dwell_s (configs/build.py)
    max_speed_m_s: float = _pos(100.0)
    max_accel_m_s2: float = _pos(1e4)
    settle_tolerance_m: float = _pos(1.0)


@dataclass(frozen=True)
class ExcitationConfig:
    """`trajectory.kind: excitation`: a Fourier series of `harmonics` harmonics of 1/period_s per
    joint about centre_rad, for `hil identify`; its coefficients are chosen for a well-conditioned
    regressor (numeric/excitation.py)."""

    harmonics: int = num(1, 50)
    centre_rad: tuple[float, float] = num(-100.0, 100.0)
    amplitude_rad: tuple[float, float] = _pos(100.0)       # q_j within centre ± amplitude
    max_speed_rad_s: tuple[float, float] = _pos(1e3)
    max_accel_rad_s2: tuple[float, float] = _pos(1e5)
    candidates: int = num(1, 10_000)                       # seeded draws tried, the best kept
    seed: int = num(0, 2**32 - 1)


@dataclass(frozen=True)
class TrajectoryConfig:
    kind: str = choice("ellipse", "eight", "pick_place", "excitation")
    period_s: float = num(0.1, 1e5)              # one lap; shorter ones no arm follows
    centre_m: tuple[float, float] = num(-20.0, 20.0)
    amplitude_m: tuple[float, float] = num(0.0, 20.0)
    approach_s: float = num(0.0, 1e5)
    pick_place: PickPlaceConfig = field()
    excitation: ExcitationConfig = field()

    def mid_point(self) -> tuple[float, float]:
        """The middle of the path (m), where the controllers take their mid pose: the centre of
        the ellipse and the eight, halfway between the two places of pick_place."""
        if self.kind != "pick_place":
            return self.centre_m
        (ax, ay), (bx, by) = self.pick_place.pick_m, self.pick_place.place_m
        return 0.5 * (ax + bx), 0.5 * (ay + by)

    def move_s(self) -> float:
        """How long each of pick_place's two moves lasts: the lap less its two dwells, halved."""
        return 0.5 * (self.period_s - 2.0 * self.pick_place.dwell_s)


@dataclass(frozen=True)
class PidConfig:
    kp: tuple[float, float] = num(0.0, 1e9)     # 0 = derived from the nominal model
    ki: tuple[float, float] = num(0.0, 1e12)
    kd: tuple[float, float] = num(0.0, 1e6)
    bandwidth_hz: float = num(0.0, 500.0)       # 0 = default of the tuning procedure
    derivative_filter_hz: float = _pos(1e4)
    recovery_band: tuple[float, float] = _pos(1.0, inf_ok=True)   # rad; .inf: no governor
    recovery_limit: tuple[float, float] = num(0.0, 1.0)           # rad: the most |d| may be
    recovery_hz: float = _pos(1e3)


@dataclass(frozen=True)
class ComputedTorqueConfig:
    """Computed torque's outer PID, in acceleration units (controller/computed_torque.py)."""

    kp: tuple[float, float] = num(0.0, 1e9)     # 1/s²; 0 = derived (3ω²)
    ki: tuple[float, float] = num(0.0, 1e12)    # 1/s³; 0 = derived (ω³)
    kd: tuple[float, float] = num(0.0, 1e6)     # 1/s; 0 = derived (3ω)
    bandwidth_hz: float = num(0.0, 500.0)       # 0 = default of the tuning procedure (PID's)
    derivative_filter_hz: float = _pos(1e4)
    recovery_band: tuple[float, float] = _pos(1.0, inf_ok=True)   # rad; .inf: no governor
    recovery_limit: tuple[float, float] = num(0.0, 1.0)           # rad: the most |d| may be
    recovery_hz: float = _pos(1e3)


@dataclass(frozen=True)
class DtsmnacConfig:
    """DTSMNAC's parameters; what each does: controller/dtsmnac.py and docs/controller.md."""

    lambda_: tuple[float, float] = num(0.0, 1e5, key="lambda")
    kd: tuple[float, float] = num(0.0, 1e5)
    reaching_memory: tuple[float, float] = num(0.0, 0.999)
    eta: tuple[float, float] = num(0.0, 1e3)
    delta: tuple[float, float] = num(0.0, 1e3)
    phi: tuple[float, float] = _pos(1e3)
    neurons: int = num(1, 4096)
    neurons_delta: int = num(1, 4096)
    history: int = num(1, 64)
    sigma_f: float | None = _pos(1e6)
    sigma_g: float | None = _pos(1e6)
    sigma_delta: float = _pos(1e6)
    centres_f: tuple[tuple[float, ...], ...] | None = num(-1e6, 1e6)
    centres_g: tuple[tuple[float, ...], ...] | None = num(-1e6, 1e6)
    centres_delta: tuple[tuple[float, ...], ...] | None = num(-1e6, 1e6)
    centres_on_path: bool = field()
    regressor: str = choice("reference", "state")
    seed: int = num(0, 2**32 - 1)
    gamma_f: float = num(0.0, 1e6)
    gamma_g: float = num(0.0, 1e6)
    gamma_delta: float = num(0.0, 1e6)
    leakage: float = num(0.0, 0.999)
    bound_f: float = _pos(1e6)
    bound_g: float = num(0.0, 0.999, lo_open=True)   # < 1: Ĝ stays invertible
    bound_delta: float = _pos(1e6)
    s_scale: float = _pos(1e3)
    velocity_scale: float = _pos(1e3)
    torque_scale: float = _pos(1e6)
    accel_scale: float = _pos(1e6)
    pairing_delay: int = num(0, 64)
    observer_hz: float = _pos(1e4)
    composite: float = num(0.0, 1e6)
    s_weight: float = num(0.0, 1e6)
    kappa: float = num(0.0, 1e6)
    integral_clip: float = _pos(1e3)
    adapt: bool = field()
    recovery_band: tuple[float, float] = _pos(1.0, inf_ok=True)   # rad; .inf: no governor
    recovery_limit: tuple[float, float] = num(0.0, 1.0)           # rad: the most |d| may be
    recovery_hz: float = _pos(1e3)


@dataclass(frozen=True)
class ControllerConfig:
    kind: str = choice(*CONTROLLERS)
    pid: PidConfig = field()
    pid_ff: PidConfig = field()                 # PID's keys: the feedback is PID's
    computed_torque: ComputedTorqueConfig = field()
    dtsmnac: DtsmnacConfig = field()


@dataclass(frozen=True)
class ModelConfig:
    """The controllers' model of the arm (controller/nominal.py; docs/controller.md, "The model"):
    M11 = a1 + 2b cos q2, M12 = a2 + b cos q2, M22 = a3, viscous B and Coulomb friction per joint.
    `form: base` is that arm (M21 = M12, C from M's Christoffel symbols); `form: paper` is eq. (2)
    as printed, whose row 2 is its own: M21 = m21[0] + m21[1] cos q2, C21 = m21[1] sin q2 q̇1."""

    form: str = choice("paper", "base")
    a1_kgm2: float = _pos(1e4)
    a2_kgm2: float = num(-1e4, 1e4)
    a3_kgm2: float = _pos(1e4)
    b_kgm2: float = num(-1e4, 1e4)
    m21_kgm2: tuple[float, float] = num(-1e4, 1e4)      # form paper only
    viscous_nms_rad: tuple[float, float] = num(0.0, 1e5)
    coulomb_nm: tuple[float, float] = num(0.0, 1e4)


@dataclass(frozen=True)
class PlantScale:
    inertia: float = _pos(100.0)
    viscous: float = num(0.0, 100.0)
    coulomb: float = num(0.0, 100.0)


@dataclass(frozen=True)
class Disturbance:
    """An external torque on one joint: a pulse (constant over its duration) or a sine."""

    joint: int = choice(1, 2)
    amplitude_nm: float = num(-1e4, 1e4)
    kind: str = field(default="pulse", metadata={"check": Check(choices=("pulse", "sine"))})
    start_s: float = field(default=0.0, metadata={"check": Check(0.0, 1e6)})
    duration_s: float | None = field(default=None, metadata={"check": Check(0.0, 1e6)})  # null: forever
    freq_hz: float = field(default=0.0, metadata={"check": Check(0.0, 1e4)})


@dataclass(frozen=True)
class PayloadChange:
    """A payload picked up (or put down) at robot time at_s."""

    at_s: float = num(0.0, 1e6)
    payload_kg: float = num(0.0, 1e3)


@dataclass(frozen=True)
class PlantConfig:
    payload_kg: float = num(0.0, 1e3, inf_ok=True)   # .inf: an immovable arm (blocked-arm tests)
    part_kg: float = num(0.0, 1e3)                   # pick_place: carried from pick to place
    scale: PlantScale = field()
    stiction_ratio: float = num(1.0, 100.0)
    substeps: int = num(1, 1000)
    q0_rad: tuple[float, float] = num(-100.0, 100.0)
    hard_stop_rad: tuple[float, float] = _pos(100.0)
    encoder_noise_counts: float = num(0.0, 1e4)
    disturbance: tuple[Disturbance, ...] = field()
    payload_change: tuple[PayloadChange, ...] = field()


@dataclass(frozen=True)
class FaultsConfig:
    seed: int = num(0, 2**32 - 1)
    node: int | None = num(1, 127)
    drop_rate: float = num(0.0, 1.0)
    delay_us: float = num(0.0, 1e7)
    jitter_us: float = num(0.0, 1e7)
    silence_at_s: float | None = num(0.0, 1e6)
    drive_fault_at_s: float | None = num(0.0, 1e6)
    bus_down_at_s: float | None = num(0.0, 1e6)
    malformed_rate: float = num(0.0, 1.0)
    encoder_glitch_rate: float = num(0.0, 1.0)
    error_frame_rate: float = num(0.0, 1.0)


@dataclass(frozen=True)
class EmulatorConfig:
    """What the emulated drives power up with that the bridge must change (docs/emulator.md)."""

    tpdo1_map: tuple[int, ...] = num(0, U32)    # 0x1A00 at power-on / reset communication
    rpdo1_map: tuple[int, ...] = num(0, U32)    # 0x1600 at power-on / reset communication
    fixed_pdo_mapping: bool = field()           # 0x1600 / 0x1A00 read-only (abort 0x06010002)
    bootup_frame: bool = field()                # false: a heartbeat where the boot-up frame would be
    sdo_ignored_after_reset: int = num(0, 100_000)  # SDO requests unanswered after each reset


# The largest chunk the log writer closes, bytes: a crash loses at most one (docs/logs.md), and a
# reader refuses a chunk that claims more than a log of this bound can hold (hil.log.mcapio).
MAX_CHUNK_SIZE = 262144


@dataclass(frozen=True)
class LogConfig:
    dir: str = field()
    path: str | None = field()
    overwrite: bool = field()
    chunk_size: int = num(1024, MAX_CHUNK_SIZE)
    compression: str = choice("zstd", "lz4", "none")
    weights_every: int = num(1, 1_000_000)
    joint_states_every: int = num(1, 1_000_000)
    raw_frames: bool = field()
    writer: str = choice("process", "inline")
    transforms_every: int = num(1, 1_000_000)
    paths_every: int = num(1, 1_000_000)
    time_origin: str = choice("wall", "zero")


@dataclass(frozen=True)
class LiveConfig:
    port: int | None = num(0, 65535)
    host: str = field()
    rate_hz: float = num(1.0, 1000.0)
    queue_messages: int = num(16, 1_000_000)
    max_clients: int = num(1, 1024)


@dataclass(frozen=True)
class Config:
    """A whole run's configuration, validated (configs.load)."""

    loop: LoopConfig
    realtime: RealtimeConfig
    bus: BusConfig
    protocol: ProtocolConfig
    joints: tuple[JointConfig, JointConfig]
    robot: RobotConfig
    safety: SafetyConfig
    trajectory: TrajectoryConfig
    model: ModelConfig
    controller: ControllerConfig
    plant: PlantConfig
    faults: FaultsConfig
    emulator: EmulatorConfig
    log: LogConfig
    live: LiveConfig
