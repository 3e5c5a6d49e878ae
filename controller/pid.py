"""PID baseline: the paper's "static PID designed for a linearized model", per joint.

Tuning procedure (controller.pid.kp/ki/kd = 0 means "derive"; all numbers for the defaults):
1. Linearise each joint of the nominal model (eq. 2) at the mid pose, the inverse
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
"""

from __future__ import annotations

import math

import numpy as np

from configs.schema import PidConfig
from controller import nominal
from controller.base import Controller, ControlTask, Samples
from controller.kinematics import inverse

PHASE_BUDGET_RAD = math.pi / 6.0


def mid_pose_q2(task: ControlTask) -> float:
    """Elbow angle at the trajectory centre: the linearisation point of the tuning."""
    rb = task.robot
    cx, cy = task.trajectory.centre_m
    return inverse(cx, cy, rb.l1_m, rb.l2_m, rb.elbow)[1]


def default_bandwidth_rad_s(t0: float, derivative_filter_hz: float) -> float:
    """ω of step 3: the crossover 3ω loses PHASE_BUDGET_RAD to delay, hold and filter."""
    lag_s = 1.5 * t0 + 1.0 / (2.0 * math.pi * derivative_filter_hz)
    return PHASE_BUDGET_RAD / (3.0 * lag_s)


def derive_gains(pid: PidConfig, task: ControlTask) -> tuple[list[float], list[float], list[float], float]:
    """(kp, ki, kd, ω) per joint; a configured non-zero gain replaces the derived one."""
    t0 = task.period_s
    bw = pid.bandwidth_hz
    w = 2.0 * math.pi * bw if bw > 0.0 else default_bandwidth_rad_s(t0, pid.derivative_filter_hz)
    m11, _, _, m22 = nominal.mass_matrix(mid_pose_q2(task))
    inertia, damping = (m11, m22), (nominal.C11_0, nominal.C22_0)
    derived = {
        "kp": [3.0 * j * w * w for j in inertia],
        "ki": [j * w ** 3 for j in inertia],
        "kd": [max(3.0 * j * w - b, 0.0) for j, b in zip(inertia, damping, strict=True)],
    }
    out = []
    for name in ("kp", "ki", "kd"):
        given = getattr(pid, name)
        out.append([g if g > 0.0 else d for g, d in zip(given, derived[name], strict=True)])
    return out[0], out[1], out[2], w


class PID(Controller):
    """Per-joint PID with filtered derivative and conditional-integration anti-windup."""

    name = "pid"

    def __init__(self, params: PidConfig, task: ControlTask) -> None:
        super().__init__()
        self.t0 = task.period_s
        self.kp, self.ki, self.kd, self.omega = derive_gains(params, task)
        self._a = math.exp(-2.0 * math.pi * params.derivative_filter_hz * self.t0)
        self.limit = list(task.torque_limit_nm)
        self._i = [0.0, 0.0]
        self._d = [0.0, 0.0]
        self._e_prev = [0.0, 0.0]
        self._q_prev = [0.0, 0.0]   # the q the last step used (measured or coasted)
        self._v = [0.0, 0.0]        # first-order-filtered joint speed (pole at ω_f), rad/s
        self._fresh = True

    def reset(self, q0: np.ndarray) -> None:
        self._i = [0.0, 0.0]
        self._d = [0.0, 0.0]
        self._e_prev = [0.0, 0.0]
        self._q_prev = [float(q0[0]), float(q0[1])]
        self._v = [0.0, 0.0]
        self._fresh = True
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        a, t0 = self._a, self.t0
        out, internals = self.tau, self.internals
        age = samples.age.tolist()   # one conversion: indexing numpy per joint costs more
        for j in (0, 1):
            q_prev = self._q_prev[j]
            if age[j] == 0 or self._fresh:
                qj = float(q[j])
                self._v[j] = a * self._v[j] + (1.0 - a) * (qj - q_prev) / t0
            else:
                qj = q_prev + self._v[j] * t0
            self._q_prev[j] = qj
            e = float(q_ref[j]) - qj
            if self._fresh:
                self._e_prev[j] = e
            d = a * self._d[j] + self.kd[j] * (1.0 - a) * (e - self._e_prev[j]) / t0
            prop = self.kp[j] * e
            lim = self.limit[j]
            i_new = min(max(self._i[j] + self.ki[j] * t0 * e, -lim), lim)
            u = prop + i_new + d
            if (u > lim and e > 0.0) or (u < -lim and e < 0.0):
                i_new = self._i[j]
                u = prop + i_new + d
            self._i[j], self._d[j], self._e_prev[j] = i_new, d, e
            out[j] = min(max(u, -lim), lim)
            self.s[j] = -e
            internals[j], internals[2 + j], internals[4 + j] = prop, i_new, d
            internals[6 + j] = -e
        self._fresh = False
        return out
