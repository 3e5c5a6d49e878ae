"""Reference trajectories of the kinematic stage (Fig. 2): Cartesian path -> IK -> q_ref.

`ellipse` is eq. (60) exactly as printed, with its centre and amplitudes from config:
    X = cx + ax sin(ω t),   Y = cy + ay cos(ω t),   ω = 2π / trajectory.period_s
(the paper calls it eight-shaped, but both axes share one frequency: an ellipse).
`eight` is a true figure-eight, the 2:1 Lissajous curve with the same centre and amplitudes
    X = cx + ax sin(2ω t),  Y = cy + ay cos(ω t)
which starts at the same point (cx, cy + ay) and crosses itself at the centre (cx, cy) at
t = T/4 and 3T/4.
`pick_place` goes back and forth on the straight line between trajectory.pick_place.pick_m
and place_m, minimum-jerk moves with a dwell at each end, starting at the pick place at rest:
    (X, Y) = pick + σ(t) (place − pick)
with σ the lap's fraction of the way (numeric/pick_place.py, which the plant's gripper and
the log's analysis time themselves by too).
`excitation` is defined in joint space: per joint a Fourier series of the lap's frequency
whose coefficients make the identification well conditioned (numeric/excitation.py); its
Cartesian reference is the forward kinematics of it.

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
from controller.kinematics import angles, elbow_cosine, forward, inverse
from numeric.excitation import checked, joint_point
from numeric.jit import kernel
from numeric.pick_place import fraction, min_jerk

# The reference's numbers, in one array for its compiled fill.
(_T0, _OMEGA, _FX, _CX, _CY, _AX, _AY, _L1, _L2, _ELBOW, _TA, _Q01, _Q02,
 _PP, _LAP, _DWELL, _MOVE, _PX, _PY, _DX, _DY, _EXC, _N) = range(23)   # excitation's series after _N


class JointReference:
    """q_ref(k), q_ref(k+1) and the Cartesian reference, filled into preallocated arrays."""

    def __init__(self, trajectory: TrajectoryConfig, robot: RobotConfig, period_s: float) -> None:
        tr = trajectory
        self.period_s = tr.period_s  # one lap (s)
        self.l1, self.l2 = robot.l1_m, robot.l2_m
        self.elbow = robot.elbow
        series = self._excitation(tr) if tr.kind == "excitation" else np.zeros(0)
        self._p = p = np.zeros(_N + len(series))  # everything else the path needs lives only here
        p[_EXC], p[_N:] = float(len(series) > 0), series
        p[_T0], p[_OMEGA], p[_FX] = period_s, 2.0 * math.pi / tr.period_s, 2.0 if tr.kind == "eight" else 1.0
        p[_CX], p[_CY] = tr.centre_m
        p[_AX], p[_AY] = tr.amplitude_m
        p[_L1], p[_L2], p[_ELBOW], p[_TA] = self.l1, self.l2, self.elbow, tr.approach_s
        if tr.kind == "pick_place":
            (ax, ay), (bx, by) = tr.pick_place.pick_m, tr.pick_place.place_m
            p[_PP], p[_LAP], p[_DWELL], p[_MOVE] = 1.0, tr.period_s, tr.pick_place.dwell_s, tr.move_s()
            p[_PX], p[_PY], p[_DX], p[_DY] = ax, ay, bx - ax, by - ay
        self._check_reachable()

    @staticmethod
    def _excitation(tr: TrajectoryConfig) -> np.ndarray:
        """The designed series, packed; ValueError (a config error) if it cannot identify the arm."""
        return checked(tr.excitation, tr.period_s).packed()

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
        return _path(self._p, t)

    def q_traj(self, t: float) -> tuple[float, float]:
        """Joint trajectory (no approach) at time t: inverse kinematics of the path (the
        excitation's own series)."""
        if self._p[_EXC] != 0.0:
            return joint_point(self._p[_N:], t)
        x, y = self.xy(t)
        return inverse(x, y, self.l1, self.l2, self.elbow)

    def start(self, q_measured: np.ndarray) -> None:
        """Remember the measured pose at the start of control: the approach starts there."""
        self._p[_Q01], self._p[_Q02] = float(q_measured[0]), float(q_measured[1])

    def fill(self, k: int, refs: np.ndarray) -> bool:
        """refs (3 × 2) = q_ref(k), q_ref(k+1) and the Cartesian reference at k, one row
        each; True while approaching. One compiled call over two arrays (each array a
        compiled call takes costs its unboxing): the path, its inverse kinematics and the
        approach blend."""
        return _fill(self._p, k, refs)


@kernel()
def _path(p: np.ndarray, t: float) -> tuple[float, float]:
    if p[_EXC] != 0.0:
        q1, q2 = joint_point(p[_N:], t)
        return forward(q1, q2, p[_L1], p[_L2])
    if p[_PP] != 0.0:
        f = fraction(t, p[_LAP], p[_DWELL], p[_MOVE])
        return p[_PX] + f * p[_DX], p[_PY] + f * p[_DY]
    w = p[_OMEGA] * t
    return p[_CX] + p[_AX] * math.sin(p[_FX] * w), p[_CY] + p[_AY] * math.cos(w)


@kernel()
def _point(p: np.ndarray, t: float) -> tuple[float, float, float, float]:
    """(q_ref1, q_ref2, x, y) at time t: the approach blend and the path point (a point of
    the path is reachable: the constructor checked)."""
    if p[_EXC] != 0.0:
        a, b = joint_point(p[_N:], t)
        x, y = forward(a, b, p[_L1], p[_L2])
    else:
        x, y = _path(p, t)
        a, b = angles(x, y, elbow_cosine(x, y, p[_L1], p[_L2]), p[_L1], p[_L2], p[_ELBOW])
    ta = p[_TA]
    if t >= ta:
        return a, b, x, y
    s = min_jerk(t / ta)
    q01, q02 = p[_Q01], p[_Q02]
    return q01 + s * (a - q01), q02 + s * (b - q02), x, y


@kernel("b1(f8[::1], i8, f8[:, ::1])")
def _fill(p: np.ndarray, k: int, refs: np.ndarray) -> bool:
    """JointReference.fill over the reference's numbers `p`."""
    t = k * p[_T0]
    a, b, x, y = _point(p, t)
    refs[0, 0], refs[0, 1] = a, b
    a1, b1, _, _ = _point(p, (k + 1) * p[_T0])
    refs[1, 0], refs[1, 1] = a1, b1
    approaching = t < p[_TA]
    if approaching:
        x, y = forward(a, b, p[_L1], p[_L2])
    refs[2, 0], refs[2, 1] = x, y
    return approaching
