"""PID baseline: the paper's "static PID designed for a linearized model", per joint.

Tuning procedure (controller.pid.kp/ki/kd = 0 means "derive"; all numbers for the defaults):
1. Linearise each joint of the model (config `model`, default eq. 2) at the mid pose, the inverse
   kinematics of the trajectory centre (q2 = 1.642 rad for the default config), as
   J_i s² + b_i s with J_i the diagonal of M̂ there (J = 1.7141, 0.9184 kg·m²) and
   b_i the constant diagonal of Ĉ (31.8192, 12.5783 N·m·s/rad).
2. Place the three closed-loop poles of J s³ + (b + Kd) s² + Kp s + Ki at −ω (triple pole):
   Kd = 3Jω − b, Kp = 3Jω², Ki = Jω³.
3. Choose ω so that the loop's crossover (≈ 3ω for this design) loses at most 30° of phase
   to what the linear design ignores: the bus's one-period dead time, the half period of
   the zero-order hold and the derivative filter's lag: 3ω (1.5 T0 + 1/ω_f) = π/6.
   With T0 = 1 ms and ω_f = 2π·100 Hz: ω = 56.45 rad/s (8.98 Hz), so
   Kp = [16 389, 8 781] N·m/rad, Ki = [3.084e5, 1.652e5] N·m/(rad·s), Kd = [258.5, 143.0] N·m·s/rad.
   controller.pid.bandwidth_hz > 0 overrides ω/2π.

Discrete form (T0): P = Kp e, I += Ki T0 e, D = first-order-filtered Kd ė (pole at ω_f,
exact discretisation, no kick on the first step), e = q_ref − q. A stale sample (lost,
late or rejected frame) is not differenced: the joint coasts on q extrapolated with the
same filtered velocity, so D sees no spurious stop and P no jump when the frame returns. Anti-windup by
conditional integration: the integrator freezes while the output is saturated at
safety.torque_limit_nm (the same limit DTSMNAC gets) and the error would push it further.
The reference passes the recovery governor first (controller/governor.py, the recovery_* keys;
off by default for PID and PID + feedforward: their gains ride a payload's jolt out).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from configs.schema import PidConfig
from controller import governor, nominal
from controller.arena import Arena, part
from controller.base import N_INTERNALS, Controller, ControlTask, Samples
from controller.governor import RecoveryGovernor, governed
from numeric.jit import kernel

PHASE_BUDGET_RAD = math.pi / 6.0
Gains = tuple[list[float], list[float], list[float], float]   # kp, ki, kd per joint; ω


def mid_pose_q2(task: ControlTask) -> float:
    """Elbow angle at the trajectory centre: the linearisation point of the tuning."""
    return task.mid_pose()[1]


def default_bandwidth_rad_s(t0: float, derivative_filter_hz: float) -> float:
    """ω of step 3: the crossover 3ω loses PHASE_BUDGET_RAD to delay, hold and filter."""
    lag_s = 1.5 * t0 + 1.0 / (2.0 * math.pi * derivative_filter_hz)
    return PHASE_BUDGET_RAD / (3.0 * lag_s)


def bandwidth_rad_s(bandwidth_hz: float, t0: float, derivative_filter_hz: float) -> float:
    """ω: the configured bandwidth, or (0) that of step 3."""
    if bandwidth_hz > 0.0:
        return 2.0 * math.pi * bandwidth_hz
    return default_bandwidth_rad_s(t0, derivative_filter_hz)


def mid_pose_inertia(task: ControlTask) -> tuple[float, float]:
    """J_i of step 1: the diagonal of M̂ at the mid pose."""
    m11, _, _, m22 = nominal.mass_matrix(nominal.coefficients(task.model), mid_pose_q2(task))
    return float(m11), float(m22)   # plain floats: numpy scalars in the gains would slow every step


def configured_or_derived(given: tuple[float, float], derived: list[float]) -> list[float]:
    """A configured non-zero gain replaces the derived one, joint by joint."""
    return [g if g > 0.0 else d for g, d in zip(given, derived, strict=True)]


def derive_gains(pid: PidConfig, task: ControlTask) -> Gains:
    """(kp, ki, kd, ω) per joint; a configured non-zero gain replaces the derived one."""
    w = bandwidth_rad_s(pid.bandwidth_hz, task.period_s, pid.derivative_filter_hz)
    inertia, damping = mid_pose_inertia(task), task.model.viscous_nms_rad
    kp = [3.0 * j * w * w for j in inertia]
    ki = [j * w ** 3 for j in inertia]
    kd = [max(3.0 * j * w - b, 0.0) for j, b in zip(inertia, damping, strict=True)]
    return (configured_or_derived(pid.kp, kp), configured_or_derived(pid.ki, ki),
            configured_or_derived(pid.kd, kd), w)


# PidCore's constants and state, arrays of its controller's arena (controller/arena.py) that
# the compiled step reads and updates: gains, the integrator's clip and the output's clamp per
# joint, T0 and the derivative filter's pole; then q, q̇, e, P, I (committed), I (proposed),
# D per joint, and 1 until the first step is committed.
_KP, _KI, _KD, _ILIM, _LIM, _T0, _A, _N_CONST = 0, 2, 4, 6, 8, 10, 11, 12
_Q, _V, _E, _P, _I, _ITRY, _D, _FRESH, _N_STATE = 0, 2, 4, 6, 8, 10, 12, 14, 15
# The parts of a PID-family controller's arena: the core's two, [τ, S, internals], the
# governor's buffer; a feedforward's model and reference rates' state after them.
_P_CORE_C, _P_CORE_ST, _P_OUT, _P_GOVERNOR, _P_MODEL, _P_RATES = range(6)


class PidCore:
    """The per-joint PID arithmetic PID, PID with feedforward and computed torque share.

    e = q_ref − q; P = Kp e; I += Ki T0 e, clipped to ±i_limit; D = Kd ė through a
    first-order filter (pole at ω_f, exact discretisation, no kick on the first step); q̇ the
    same filter on the difference of q. A stale sample is not differenced: the joint coasts
    on q extrapolated with its filtered speed. `core_update` proposes the integrator's next
    value (I proposed); the caller `hold`s it where its output saturates (conditional
    integration), then `commit`s the step. Its numbers live in `c` and `st`, the arrays the
    controller's compiled step passes to those kernels.
    """

    def __init__(self, kp: list[float], ki: list[float], kd: list[float], t0: float,
                 derivative_filter_hz: float, i_limit: list[float], limit: Sequence[float],
                 c: np.ndarray, st: np.ndarray) -> None:
        """`limit`: the output's clamp (N·m, or rad/s² for computed torque's acceleration);
        `c` (_N_CONST) and `st` (_N_STATE): zeroed arrays to hold the core."""
        c[_KP : _KP + 2], c[_KI : _KI + 2], c[_KD : _KD + 2] = kp, ki, kd
        c[_ILIM : _ILIM + 2], c[_LIM : _LIM + 2] = i_limit, limit
        c[_T0], c[_A] = t0, math.exp(-2.0 * math.pi * derivative_filter_hz * t0)
        self.c, self.st = c, st

    def reset(self, q0: np.ndarray) -> None:
        st = self.st
        st[:] = 0.0
        st[_Q], st[_Q + 1] = float(q0[0]), float(q0[1])
        st[_FRESH] = 1.0


@kernel()
def core_update(c: np.ndarray, st: np.ndarray, q: np.ndarray, q_ref: np.ndarray, age: np.ndarray) -> None:
    """This step's q, q̇, e, P, D and proposed I, per joint."""
    a, t0 = c[_A], c[_T0]
    fresh = st[_FRESH] != 0.0
    for j in range(2):
        q_prev = st[_Q + j]
        if age[j] == 0 or fresh:
            qj = q[j]
            st[_V + j] = a * st[_V + j] + (1.0 - a) * (qj - q_prev) / t0
        else:
            qj = q_prev + st[_V + j] * t0
        st[_Q + j] = qj
        e = q_ref[j] - qj
        e_prev = e if fresh else st[_E + j]
        st[_D + j] = a * st[_D + j] + c[_KD + j] * (1.0 - a) * (e - e_prev) / t0
        st[_P + j] = c[_KP + j] * e
        lim = c[_ILIM + j]
        st[_ITRY + j] = min(max(st[_I + j] + c[_KI + j] * t0 * e, -lim), lim)
        st[_E + j] = e


@kernel()
def hold(st: np.ndarray, j: int) -> float:
    """Keep joint j's integrator where it was (its output saturates); its value."""
    st[_ITRY + j] = st[_I + j]
    return st[_I + j]


@kernel()
def commit(st: np.ndarray) -> None:
    st[_I], st[_I + 1] = st[_ITRY], st[_ITRY + 1]
    st[_FRESH] = 0.0


@kernel()
def pid_law(c: np.ndarray, st: np.ndarray, out: np.ndarray, q: np.ndarray, q_ref: np.ndarray,
            age: np.ndarray, ff1: float, ff2: float, has_ff: bool) -> None:
    """PID's step on the (governed) reference: the core's update, the feedforward (ff1, ff2)
    added inside the saturation check, conditional integration, then out = [τ, S, internals]."""
    core_update(c, st, q, q_ref, age)
    for j in range(2):
        e, prop, i_new, d = st[_E + j], st[_P + j], st[_ITRY + j], st[_D + j]
        f = ff2 if j else ff1
        lim = c[_LIM + j]
        u = prop + i_new + d
        if has_ff:
            u = u + f
        if (u > lim and e > 0.0) or (u < -lim and e < 0.0):
            i_new = hold(st, j)
            u = prop + i_new + d
            if has_ff:
                u = u + f
        out[j] = min(max(u, -lim), lim)
        out[2 + j] = -e
        out[4 + j], out[6 + j], out[8 + j] = prop, i_new, d
        out[10 + j] = f if has_ff else -e
    commit(st)


class PID(Controller):
    """Per-joint PID with filtered derivative and conditional-integration anti-windup; a
    subclass adds a feedforward inside the saturation check (`_law`, its compiled step, and
    `_parts`, the arena parts it needs besides PID's)."""

    name = "pid"

    def __init__(self, params: PidConfig, task: ControlTask) -> None:
        super().__init__()
        self.limit = list(task.torque_limit_nm)
        kp, ki, kd, _ = derive_gains(params, task)
        arena = Arena([(_N_CONST,), (_N_STATE,), (4 + N_INTERNALS,), (governor.SIZE,), *self._parts(task)])
        self._arena, self.arena_parts = arena.buffer, arena.parts
        c, st, out, governor_buffer = arena.parts[:4]
        self.tau, self.s, self.internals = out[:2], out[2:4], out[4:]
        self.core = PidCore(kp, ki, kd, task.period_s, params.derivative_filter_hz, self.limit, self.limit,
                            c, st)
        self.governor = RecoveryGovernor.of(params, task.period_s, governor_buffer)
        self._law: Callable[..., None] = _pid_step

    def _parts(self, task: ControlTask) -> list[tuple[int, ...]]:
        """The shapes of the arena parts after PID's own (a feedforward's)."""
        return []

    def reset(self, q0: np.ndarray) -> None:
        self.core.reset(q0)
        self.governor.reset()
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        self._law(self._arena, q, q_ref, q_ref_next, samples.age)
        return self.tau


@kernel("void(f8[::1], f8[:], f8[:], f8[:], i8[::1])")
def _pid_step(arena: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
              age: np.ndarray) -> None:
    """PID.step over its arena in one compiled call: the governed reference, then the law."""
    r, _ = governed(part(arena, _P_GOVERNOR), q, q_ref, q_ref_next, age)
    pid_law(part(arena, _P_CORE_C), part(arena, _P_CORE_ST), part(arena, _P_OUT), q, r, age, 0.0, 0.0, False)
