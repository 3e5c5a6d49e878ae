"""The emulator's TRUE plant of the SR-800: first two joints in the horizontal plane.

    M(q) q̈ + C(q, q̇) q̇ + B q̇ + f(q̇) = τ + τ_dist

This is deliberately its own physics, not the controller's nominal model (docs/design.md §2):
the two share parameters through config only. The substeps are one loop compiled with
numba at import (explicit signatures; `cache=True`), because the emulator calls `step()`
every 1 ms and ten substeps of interpreted float arithmetic cost ~7.5 µs of the lockstep
cycle; compiled, the whole `step()` is ~1.3 µs, most of it the call from Python.

Model (paper eq. (2) made physically consistent, see docs/plant.md):
- M11 = a1 + 2 b cos q2, M12 = M21 = a2 + b cos q2, M22 = a3, with the paper's
  a1 = 1.7277, b = 0.0954, a2 = 0.0918, a3 = 0.9184 (× plant.scale.inertia), plus a point
  payload m at the end effector: a1 += m (l1² + l2²), b += m l1 l2, a2 += m l2², a3 += m l2².
  ERRATUM: the paper prints M21 = 0.3340 + 0.3418 cos q2 ≠ M12; we use M21 = M12 (as a
  public model of the same robot does) so that M is symmetric positive definite.
- C from the Christoffel symbols of that M, so Ṁ − 2C is skew-symmetric and the arm
  without friction conserves energy: with h = −b sin q2,
  C q̇ = [h (2 q̇1 q̇2 + q̇2²), −h q̇1²]. The paper's printed C is not consistent with M;
  its constant diagonal terms 31.8192 and 12.5783 are kept as viscous friction B.
- Coulomb friction 1.0256 / 1.7842 N·m (× plant.scale.coulomb) with a Karnopp stick/slip
  switch: inside a small velocity band a joint sticks (velocity exactly 0) unless holding
  it needs more than the breakaway torque plant.stiction_ratio × Coulomb. Plain sign(q̇)
  chatters at zero speed in a fixed-step integrator.

Integrator: semi-implicit (symplectic) Euler with plant.substeps fixed substeps per call.
The fastest mode is the viscous one, |λ| = max eig(M⁻¹B) ≈ 24 1/s, so λh ≈ 0.0024 at
h = 0.1 ms, far inside the stability limit of 2; symplectic Euler adds no secular energy
drift to the conservative part, needs one force evaluation per substep (the stick/slip
switch is decided once per substep, which RK schemes handle badly), and is deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from configs.schema import Config, Disturbance, PlantConfig, RobotConfig
from numeric.jit import kernel
from numeric.pick_place import Schedule

# Paper eq. (2) inertia constants (kg·m²) and friction (N·m·s/rad, N·m).
A1, B_COS, A2, A3 = 1.7277, 0.0954, 0.0918, 0.9184
VISCOUS = (31.8192, 12.5783)
COULOMB = (1.0256, 1.7842)

# Stick band (rad/s). A joint decelerated by friction alone changes speed by at most about
# (Fc + Fs)·max(M⁻¹)·h ≈ 6e-4 rad/s per 0.1 ms substep with the defaults, so it cannot skip
# the band of width 2e-3; a zero-crossing guard catches larger friction settings.
STICK_BAND = 1e-3


# Layout of the constants array the compiled substeps read (SR800Plant._c).
_A1, _B, _A2, _A3, _VISC1, _VISC2, _FC1, _FC2, _FS1, _FS2, _STOP1, _STOP2 = range(12)


class SR800Plant:
    """Two-joint SR-800 arm: state q, dq (rad, rad/s) and robot time t (s)."""

    def __init__(self, plant: PlantConfig, robot: RobotConfig, period_s: float,
                 grips: Schedule | None = None) -> None:
        self.period_s = period_s
        self.substeps = plant.substeps
        self.l1, self.l2 = robot.l1_m, robot.l2_m
        scale = plant.scale
        self._si = scale.inertia
        sv, sc = scale.viscous, scale.coulomb
        ratio = plant.stiction_ratio
        stops = plant.hard_stop_rad
        self._c = np.zeros(12)
        c = self._c
        c[_VISC1], c[_VISC2] = VISCOUS[0] * sv, VISCOUS[1] * sv
        c[_FC1], c[_FC2] = COULOMB[0] * sc, COULOMB[1] * sc
        c[_FS1], c[_FS2] = c[_FC1] * ratio, c[_FC2] * ratio
        c[_STOP1], c[_STOP2] = float(stops[0]), float(stops[1])
        rows = [_disturbance_row(d) for d in plant.disturbance]
        self._dist = np.array(rows, dtype=float).reshape(len(rows), 6)
        self._changes = sorted((ch.at_s, ch.payload_kg) for ch in plant.payload_change)
        # pick_place: the part the gripper holds on top of the payload, and its next event
        self._grips, self._part_kg, self._base = grips, plant.part_kg, plant.payload_kg
        self._grip_e, self._held = 0, False   # the next gripper event; whether the part is held
        self._grip_at = grips.grip(0)[0] if grips is not None else math.inf
        self._set_payload(plant.payload_kg)
        q0 = plant.q0_rad
        self.x = np.array([q0[0], q0[1], 0.0, 0.0])   # the state q1, q2, q̇1, q̇2 (q and dq view it)
        self.q, self.dq = self.x[:2], self.x[2:]
        self.t = 0.0

    @classmethod
    def of(cls, config: Config) -> SR800Plant:
        """The plant a run emulates: its arm, stepped at its period, gripping the part by
        itself when the trajectory is pick_place."""
        grips = Schedule.of(config.trajectory) if config.trajectory.kind == "pick_place" else None
        return cls(config.plant, config.robot, config.loop.period_s, grips)

    @property
    def payload_kg(self) -> float:
        """What the tip carries now: plant.payload_kg (as payload_change left it) + the part if held."""
        return self._payload

    def _set_payload(self, kg: float) -> None:
        si, l1, l2, c = self._si, self.l1, self.l2, self._c
        self._payload = kg
        c[_A1] = A1 * si + kg * (l1 * l1 + l2 * l2)
        c[_B] = B_COS * si + kg * l1 * l2
        c[_A2] = A2 * si + kg * l2 * l2
        c[_A3] = A3 * si + kg * l2 * l2

    def mass_matrix(self, q2: float) -> tuple[float, float, float]:
        """(M11, M12 = M21, M22) at elbow angle q2 with the current payload."""
        c, b = self._c, float(self._c[_B])
        cq = math.cos(q2)
        return float(c[_A1]) + 2.0 * b * cq, float(c[_A2]) + b * cq, float(c[_A3])

    def base_parameters(self) -> tuple[float, ...]:
        """(a1, a2, a3, b, B1, B2, Fc1, Fc2) with the current payload: the `model` section's
        numbers (form base) that `hil identify` should find for this arm."""
        c = self._c
        return tuple(float(c[i]) for i in (_A1, _A2, _A3, _B, _VISC1, _VISC2, _FC1, _FC2))

    def coriolis(self, q2: float, dq1: float, dq2: float) -> tuple[float, float]:
        """C(q, q̇) q̇ (N·m), from the Christoffel symbols of `mass_matrix`."""
        h = -float(self._c[_B]) * math.sin(q2)
        return h * (2.0 * dq1 + dq2) * dq2, -h * dq1 * dq1

    def kinetic_energy(self) -> float:
        """½ q̇ᵀ M(q) q̇ (J)."""
        m11, m12, m22 = self.mass_matrix(float(self.q[1]))
        v1, v2 = float(self.dq[0]), float(self.dq[1])
        return 0.5 * (m11 * v1 * v1 + 2.0 * m12 * v1 * v2 + m22 * v2 * v2)

    def disturbance(self, t: float) -> tuple[float, float]:
        """External torque (N·m) on (joint 1, joint 2) at robot time t."""
        return _disturbance(self._dist, t)

    def step(self, tau: Sequence[float] | np.ndarray, dt: float | None = None) -> None:
        """Advance dt (default loop.period_s) holding joint torque tau (N·m).

        A payload change or gripper event due within the step splits it: the substeps before
        it, the change (momentum exchange, in Python: it happens once), the substeps after."""
        if dt is None:
            dt = self.period_s
        n = self.substeps
        h = dt / n
        t1, t2 = tau  # (the kernel takes them as f8: no float() calls needed)
        t0 = self.t
        k = 0
        changes = self._changes
        last = t0 + (n - 1) * h
        while (changes and changes[0][0] <= last) or self._grip_at <= last:
            at = changes[0][0] if changes and changes[0][0] <= self._grip_at else self._grip_at
            kc = k
            while t0 + kc * h < at:
                kc += 1
            _substeps(self.x, self._c, self._dist, t1, t2, t0, h, k, kc)
            self._apply_next_change()
            k = kc
        _substeps(self.x, self._c, self._dist, t1, t2, t0, h, k, n)
        self.t = t0 + n * h

    def next_event_s(self) -> float:
        """Robot time of the next payload change or gripper event (inf: none left); `step`
        splits the step it falls in."""
        return min(self._changes[0][0] if self._changes else math.inf, self._grip_at)

    def _apply_next_change(self) -> None:
        """The earlier of the next payload change and the next gripper event (a tie: the
        payload change first); the tip then carries the payload plus the part if held."""
        if self._changes and self._changes[0][0] <= self._grip_at:
            self._base = self._changes.pop(0)[1]
        else:
            assert self._grips is not None
            self._held = self._grips.grip(self._grip_e)[1]
            self._grip_e += 1
            self._grip_at = self._grips.grip(self._grip_e)[0]
        self._pick_payload(self._base + (self._part_kg if self._held else 0.0))

    def _pick_payload(self, kg: float) -> None:
        """Carry `kg` from now on, exchanging momentum with the arm.

        Gripping a payload at rest is an inelastic collision: generalized momentum M q̇ is
        conserved. Releasing one leaves q̇ unchanged (the payload leaves with its speed).
        """
        q2, v1, v2 = float(self.x[1]), float(self.x[2]), float(self.x[3])
        m11, m12, m22 = self.mass_matrix(q2)
        p1, p2 = m11 * v1 + m12 * v2, m12 * v1 + m22 * v2
        grows = kg > self._payload
        self._set_payload(kg)
        if not grows:
            return
        m11, m12, m22 = self.mass_matrix(q2)
        inv = 1.0 / (m11 * m22 - m12 * m12)
        self.x[2], self.x[3] = (m22 * p1 - m12 * p2) * inv, (m11 * p2 - m12 * p1) * inv


@kernel()
def _disturbance(dist: np.ndarray, t: float) -> tuple[float, float]:
    """Sum of the rows [joint index, is_sine, start, end, amplitude, ω] active at t."""
    d1 = d2 = 0.0
    for r in range(dist.shape[0]):
        j, sine, start, end, amp, omega = dist[r]
        if start <= t < end:
            v = amp * math.sin(omega * (t - start)) if sine != 0.0 else amp
            if j == 0.0:
                d1 += v
            else:
                d2 += v
    return d1, d2


@kernel()
def _stick_slip(
    fc1: float, fc2: float, fs1: float, fs2: float, m11: float, m12: float, m22: float,
    u1: float, u2: float, v1: float, v2: float, in1: bool, in2: bool,
) -> tuple[float, float, bool, bool]:
    """Karnopp switch: Coulomb friction (f1, f2) and which in-band joints stick.

    A joint in the band is held (q̈ = 0) with whatever friction that takes, given the
    other joint's motion, as long as that is within breakaway; otherwise it is released
    with the breakaway torque opposing the push. Two joints: at most two rounds.
    """
    f1 = 0.0 if in1 else math.copysign(fc1, v1)
    f2 = 0.0 if in2 else math.copysign(fc2, v2)
    hold1, hold2 = in1, in2
    while hold1 or hold2:
        if hold1 and hold2:
            r1, r2 = u1, u2
        elif hold1:
            r1, r2 = u1 - m12 * (u2 - f2) / m22, f2
        else:
            r1, r2 = f1, u2 - m12 * (u1 - f1) / m11
        slip1 = hold1 and abs(r1) > fs1
        slip2 = hold2 and abs(r2) > fs2
        if not (slip1 or slip2):
            return (r1 if hold1 else f1), (r2 if hold2 else f2), hold1, hold2
        if slip1:
            hold1, f1 = False, math.copysign(fs1, r1)
        if slip2:
            hold2, f2 = False, math.copysign(fs2, r2)
    return f1, f2, False, False


@kernel()
def _hard_stop(
    s1: float, s2: float, q1: float, q2: float, v1: float, v2: float, m11: float, m12: float, m22: float
) -> tuple[float, float, float, float]:
    """Inelastic end stops: clamp the angle and cancel the velocity into the stop.

    The stop's impulse acts on one joint only, so it also changes the other joint's
    speed through M (Δq̇ = M⁻¹ e_i λ): kinetic energy can only drop.
    """
    hit1 = (q1 > s1 and v1 > 0.0) or (q1 < -s1 and v1 < 0.0)
    hit2 = (q2 > s2 and v2 > 0.0) or (q2 < -s2 and v2 < 0.0)
    q1 = min(max(q1, -s1), s1)
    q2 = min(max(q2, -s2), s2)
    if hit1 and hit2:
        return q1, q2, 0.0, 0.0
    if hit1:
        return q1, q2, 0.0, v2 + v1 * m12 / m22
    if hit2:
        return q1, q2, v1 + v2 * m12 / m11, 0.0
    return q1, q2, v1, v2


@kernel("void(f8[::1], f8[::1], f8[:, ::1], f8, f8, f8, f8, i8, i8)")
def _substeps(x: np.ndarray, c: np.ndarray, dist: np.ndarray, t1: float, t2: float,
              t0: float, h: float, k0: int, k1: int) -> None:
    """Substeps k0 … k1−1 (of length h, of a step that began at t0) on x = [q1, q2, q̇1, q̇2]."""
    q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
    a1, b, a2, m22 = c[_A1], c[_B], c[_A2], c[_A3]
    b2 = 2.0 * b
    B1, B2 = c[_VISC1], c[_VISC2]
    fc1, fc2, fs1, fs2 = c[_FC1], c[_FC2], c[_FS1], c[_FS2]
    stop1, stop2 = c[_STOP1], c[_STOP2]
    band = STICK_BAND
    timed = dist.shape[0] > 0
    for k in range(k0, k1):
        cq = math.cos(q2)
        m11 = a1 + b2 * cq
        m12 = a2 + b * cq
        hc = -b * math.sin(q2)
        ih = h / (m11 * m22 - m12 * m12)
        # Everything but Coulomb friction: τ + τ_dist − C q̇ − B q̇.
        u1 = t1 - hc * (2.0 * v1 + v2) * v2 - B1 * v1
        u2 = t2 + hc * v1 * v1 - B2 * v2
        if timed:
            d1, d2 = _disturbance(dist, t0 + k * h)
            u1 += d1
            u2 += d2
        in1 = -band < v1 < band
        in2 = -band < v2 < band
        if in1 or in2:
            if in1 and in2 and -fs1 <= u1 <= fs1 and -fs2 <= u2 <= fs2:
                v1 = v2 = 0.0  # both stuck: the fast path of _stick_slip's first round
                continue
            f1, f2, hold1, hold2 = _stick_slip(fc1, fc2, fs1, fs2, m11, m12, m22, u1, u2, v1, v2, in1, in2)
        else:  # both moving, the common case
            f1, f2, hold1, hold2 = math.copysign(fc1, v1), math.copysign(fc2, v2), False, False
        w1, w2 = u1 - f1, u2 - f2
        n1 = 0.0 if hold1 else v1 + (m22 * w1 - m12 * w2) * ih
        n2 = 0.0 if hold2 else v2 + (m11 * w2 - m12 * w1) * ih
        # Friction can stop a joint but never reverse it within one substep.
        if n1 * v1 < 0.0 and not in1 and (v1 + (m22 * u1 - m12 * u2) * ih) * v1 > 0.0:
            n1 = 0.0
        if n2 * v2 < 0.0 and not in2 and (v2 + (m11 * u2 - m12 * u1) * ih) * v2 > 0.0:
            n2 = 0.0
        v1, v2 = n1, n2
        q1 += v1 * h
        q2 += v2 * h
        if not (-stop1 <= q1 <= stop1 and -stop2 <= q2 <= stop2):
            q1, q2, v1, v2 = _hard_stop(stop1, stop2, q1, q2, v1, v2, m11, m12, m22)
    x[0], x[1], x[2], x[3] = q1, q2, v1, v2


def _disturbance_row(d: Disturbance) -> tuple[int, bool, float, float, float, float]:
    """(joint index, is_sine, start, end, amplitude, ω) of one plant.disturbance entry: a row
    of the array `_disturbance` reads."""
    end = math.inf if d.duration_s is None else d.start_s + d.duration_s
    return d.joint - 1, d.kind == "sine", d.start_s, end, d.amplitude_nm, 2.0 * math.pi * d.freq_hz
