"""Reference trajectories of the kinematic stage (Fig. 2): Cartesian path -> IK -> q_ref.

`ellipse` is eq. (60) exactly as printed, with its centre and amplitudes from config:
    X = cx + ax sin(ω t),   Y = cy + ay cos(ω t),   ω = 2π / trajectory.period_s
(the paper calls it eight-shaped, but both axes share one frequency: an ellipse).
`eight` is a true figure-eight, the 2:1 Lissajous curve with the same centre and amplitudes
    X = cx + ax sin(2ω t),  Y = cy + ay cos(ω t)
which starts at the same point (cx, cy + ay) and crosses itself at the centre (cx, cy) at
t = T/4 and 3T/4.

Approach: the arm starts wherever it is. Over trajectory.approach_s the reference blends
from the measured pose q0 onto the moving joint trajectory,
    q_ref(t) = q0 + s(t/Ta) (q_traj(t) − q0),  s(u) = 10u³ − 15u⁴ + 6u⁵,
which starts at rest at q0 (s, s', s'' vanish at 0) and joins q_traj with matching
position, velocity and acceleration (s = 1, s' = s'' = 0 at 1): never a step.
Trajectory time starts at k = 0, so lap n is [n T, (n+1) T) including the approach.
"""

from __future__ import annotations

import math

import numpy as np

from configs.schema import Config, RobotConfig, TrajectoryConfig
from controller.kinematics import forward, inverse


class JointReference:
    """q_ref(k), q_ref(k+1) and the Cartesian reference, filled into preallocated arrays."""

    def __init__(self, trajectory: TrajectoryConfig, robot: RobotConfig, period_s: float) -> None:
        tr = trajectory
        self.kind = tr.kind
        self.period_s = tr.period_s
        self.approach_s = tr.approach_s
        self.t0 = period_s
        self.cx, self.cy = tr.centre_m
        self.ax, self.ay = tr.amplitude_m
        self.l1, self.l2 = robot.l1_m, robot.l2_m
        self.elbow = robot.elbow
        self.omega = 2.0 * math.pi / self.period_s
        self._fx = 2.0 if self.kind == "eight" else 1.0
        self._q0 = (0.0, 0.0)
        self._next_k = -1
        self._next = (0.0, 0.0, 0.0, 0.0)   # _q of cycle _next_k
        self._check_reachable()

    @classmethod
    def of(cls, config: Config) -> JointReference:
        """The reference of a run: its trajectory, on its arm, sampled at its period."""
        return cls(config.trajectory, config.robot, config.loop.period_s)

    def _check_reachable(self) -> None:
        """Fail at construction, not mid-run, if any point of the path is out of reach."""
        for t in np.linspace(0.0, self.period_s, 721):
            inverse(*self.xy(float(t)), self.l1, self.l2, self.elbow)

    def xy(self, t: float) -> tuple[float, float]:
        """Cartesian path at time t (s)."""
        w = self.omega * t
        return self.cx + self.ax * math.sin(self._fx * w), self.cy + self.ay * math.cos(w)

    def q_traj(self, t: float) -> tuple[float, float]:
        """Joint trajectory (no approach) at time t: inverse kinematics of the path."""
        x, y = self.xy(t)
        return inverse(x, y, self.l1, self.l2, self.elbow)

    def start(self, q_measured: np.ndarray) -> None:
        """Remember the measured pose at the start of control: the approach starts there."""
        self._q0 = (float(q_measured[0]), float(q_measured[1]))
        self._next_k = -1

    def _q(self, t: float) -> tuple[float, float, float, float]:
        """(q_ref1, q_ref2, x, y) at time t: the approach blend and the path point."""
        x, y = self.xy(t)
        a, b = inverse(x, y, self.l1, self.l2, self.elbow)
        ta = self.approach_s
        if t >= ta:
            return a, b, x, y
        u = t / ta
        s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        p, r = self._q0
        return p + s * (a - p), r + s * (b - r), x, y

    def fill(self, k: int, q_ref: np.ndarray, q_ref_next: np.ndarray, xy_ref: np.ndarray) -> bool:
        """q_ref(k), q_ref(k+1) and the Cartesian reference at k; True while approaching.

        Cycles come in order, so q_ref(k) is usually the q_ref(k+1) of the call before:
        one inverse kinematics per cycle instead of two (same floats either way)."""
        t = k * self.t0
        a, b, x, y = self._next if k == self._next_k else self._q(t)
        q_ref[0], q_ref[1] = a, b
        nxt = self._next = self._q((k + 1) * self.t0)
        self._next_k = k + 1
        q_ref_next[0], q_ref_next[1] = nxt[0], nxt[1]
        approaching = t < self.approach_s
        xy_ref[0], xy_ref[1] = forward(a, b, self.l1, self.l2) if approaching else (x, y)
        return approaching
