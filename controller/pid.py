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
from collections.abc import Sequence

import numpy as np

from configs.schema import PidConfig
from controller import nominal
from controller.base import Controller, ControlTask, Samples
from controller.governor import RecoveryGovernor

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


class PidCore:
    """The per-joint PID arithmetic PID, PID with feedforward and computed torque share.

    e = q_ref − q; P = Kp e; I += Ki T0 e, clipped to ±i_limit; D = Kd ė through a
    first-order filter (pole at ω_f, exact discretisation, no kick on the first step); q̇ the
    same filter on the difference of q. A stale sample is not differenced: the joint coasts
    on q extrapolated with its filtered speed. `update` proposes the integrator's next value
    (`i_try`); the caller `hold`s it where its output saturates (conditional integration),
    then `commit`s the step.
    """

    def __init__(self, kp: list[float], ki: list[float], kd: list[float], t0: float,
                 derivative_filter_hz: float, i_limit: list[float]) -> None:
        self.kp, self.ki, self.kd, self.t0 = kp, ki, kd, t0
        self.a = math.exp(-2.0 * math.pi * derivative_filter_hz * t0)
        self.i_limit = i_limit
        self.q = [0.0, 0.0]       # the q of this step (measured or coasted)
        self.v = [0.0, 0.0]       # first-order-filtered joint speed (pole at ω_f), rad/s
        self.e = [0.0, 0.0]
        self.p = [0.0, 0.0]
        self.i = [0.0, 0.0]       # the integrator as committed
        self.i_try = [0.0, 0.0]   # its value if this step integrates
        self.d = [0.0, 0.0]
        self._fresh = True

    def reset(self, q0: np.ndarray) -> None:
        self.q = [float(q0[0]), float(q0[1])]
        self.v = [0.0, 0.0]
        self.e = [0.0, 0.0]
        self.p = [0.0, 0.0]
        self.i = [0.0, 0.0]
        self.i_try = [0.0, 0.0]
        self.d = [0.0, 0.0]
        self._fresh = True

    def update(self, q: np.ndarray, q_ref: np.ndarray, age: list[int]) -> None:
        """This step's q, q̇, e, P, D and proposed I, per joint."""
        a, t0 = self.a, self.t0
        for j in (0, 1):
            q_prev = self.q[j]
            if age[j] == 0 or self._fresh:
                qj = float(q[j])
                self.v[j] = a * self.v[j] + (1.0 - a) * (qj - q_prev) / t0
            else:
                qj = q_prev + self.v[j] * t0
            self.q[j] = qj
            e = float(q_ref[j]) - qj
            e_prev = e if self._fresh else self.e[j]
            self.d[j] = a * self.d[j] + self.kd[j] * (1.0 - a) * (e - e_prev) / t0
            self.p[j] = self.kp[j] * e
            lim = self.i_limit[j]
            self.i_try[j] = min(max(self.i[j] + self.ki[j] * t0 * e, -lim), lim)
            self.e[j] = e

    def hold(self, j: int) -> float:
        """Keep joint j's integrator where it was (its output saturates); its value."""
        self.i_try[j] = self.i[j]
        return self.i[j]

    def commit(self) -> None:
        self.i[0], self.i[1] = self.i_try
        self._fresh = False


class PID(Controller):
    """Per-joint PID with filtered derivative and conditional-integration anti-windup;
    `feedforward` (none here) is added to its output, inside the saturation check."""

    name = "pid"

    def __init__(self, params: PidConfig, task: ControlTask) -> None:
        super().__init__()
        self.limit = list(task.torque_limit_nm)
        kp, ki, kd, _ = derive_gains(params, task)
        self.core = PidCore(kp, ki, kd, task.period_s, params.derivative_filter_hz, self.limit)
        self.governor = RecoveryGovernor.of(params, task.period_s)

    def reset(self, q0: np.ndarray) -> None:
        self.core.reset(q0)
        self.governor.reset()
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def feedforward(self, q_ref: np.ndarray, q_ref_next: np.ndarray) -> Sequence[float] | None:
        """Torque added to the feedback, per joint; None: nothing is added (plain PID)."""
        return None

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        core, out, internals = self.core, self.tau, self.internals
        if self.governor.enabled:   # else the law's inputs are the reference itself
            q_ref, q_ref_next = self.governor.references(q, q_ref, q_ref_next, samples.age)
        ff = self.feedforward(q_ref, q_ref_next)
        core.update(q, q_ref, samples.age.tolist())   # one conversion: per-joint numpy costs more
        for j in (0, 1):
            e, prop, i_new, d = core.e[j], core.p[j], core.i_try[j], core.d[j]
            lim = self.limit[j]
            u = prop + i_new + d if ff is None else prop + i_new + d + ff[j]
            if (u > lim and e > 0.0) or (u < -lim and e < 0.0):
                i_new = core.hold(j)
                u = prop + i_new + d if ff is None else prop + i_new + d + ff[j]
            out[j] = min(max(u, -lim), lim)
            self.s[j] = -e
            internals[j], internals[2 + j], internals[4 + j] = prop, i_new, d
            internals[6 + j] = -e if ff is None else ff[j]
        core.commit()
        return out
