"""`trajectory.kind: excitation`: the periodic joint trajectory an identification run follows.

Per joint j, a finite Fourier series of the lap's frequency ω = 2π / trajectory.period_s
(the standard excitation of robot identification, band-limited to N ω):

    q_j(t) = c_j + Σ_{l=1..N} (A_jl sin(l ω t) + B_jl cos(l ω t))

Its mean is the centre c_j, it repeats exactly every lap (so logs of whole laps average the
noise, not the trajectory) and it has no content above N ω (a smooth torque, no resonance
excited). The coefficients are chosen so that least squares on the regressor
(numeric/regressor.py) is well conditioned: `candidates` seeded random draws (Σ_l B_jl = 0,
so q(0) is the centre: the approach from the measured pose ends there) (harmonic l
drawn with spread 1/l, so each harmonic adds about as much speed), each scaled per joint to
the largest size within its amplitude, speed and acceleration limits (all three are linear
in the coefficients, so one factor fits the tightest exactly), and the draw whose
column-scaled regressor over one lap has the smallest condition number is kept, then polished
by a seeded random search that keeps only improvements. Deterministic for a given config.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from configs.schema import ExcitationConfig
from numeric.jit import kernel
from numeric.regressor import condition_number, regressor

GRID = 1000          # samples of one lap the limits and the condition number are evaluated on
POLISH_STEPS = 100   # random-search steps after the best draw
MAX_CONDITION = 100.0   # above it a run is refused: no excitation to identify the arm from


@dataclass(frozen=True)
class Excitation:
    """One designed excitation: q(t) = centre + sin_coef · sin(lωt) + cos_coef · cos(lωt)."""

    centre: tuple[float, float]
    omega: float
    sin_coef: np.ndarray    # (2, N), rad
    cos_coef: np.ndarray    # (2, N), rad
    condition: float        # of the column-scaled regressor over one lap

    def rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ at the times t, each (len(t), 2)."""
        return _rates(self.centre, self.omega, self.sin_coef, self.cos_coef, t)

    def describe(self) -> str:
        """One line for the user: the band and the condition number the design reached. It is the
        config check's verdict, printed before the run starts (a run may still fail after it)."""
        n, f = self.sin_coef.shape[1], self.omega / (2.0 * math.pi)
        return (f"config check: trajectory.excitation accepted: {n} harmonics of {f:.4g} Hz (up to "
                f"{n * f:.4g} Hz), regressor condition number {self.condition:.3g} (columns scaled to unit "
                f"norm, one lap; at most {MAX_CONDITION:g} accepted)")

    def packed(self) -> np.ndarray:
        """[ω, N, c1, c2, A_1·, B_1·, A_2·, B_2·]: the numbers `joint_point` reads."""
        n = self.sin_coef.shape[1]
        return np.concatenate([[self.omega, n, *self.centre], self.sin_coef[0], self.cos_coef[0],
                               self.sin_coef[1], self.cos_coef[1]])


def _rates(centre: tuple[float, float], omega: float, a: np.ndarray, b: np.ndarray,
           t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = omega * np.arange(1, a.shape[1] + 1)
    s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
    q = np.asarray(centre) + s @ a.T + c @ b.T
    v = (c * w) @ a.T - (s * w) @ b.T
    acc = -(s * w * w) @ a.T - (c * w * w) @ b.T
    return q, v, acc


def _fit_limits(cfg: ExcitationConfig, omega: float, a: np.ndarray, b: np.ndarray,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a, b scaled per joint to the largest excitation within its three limits, b first made to
    sum to zero per joint: the lap starts at the centre, where the approach leads the arm."""
    b = b - b.mean(axis=1, keepdims=True)
    q, v, acc = _rates((0.0, 0.0), omega, a, b, t)
    peaks = np.stack([np.max(np.abs(x), axis=0) for x in (q, v, acc)])       # (3, 2)
    limits = np.array([cfg.amplitude_rad, cfg.max_speed_rad_s, cfg.max_accel_rad_s2])
    scale = np.min(limits / peaks, axis=0)[:, None]
    return a * scale, b * scale


def _condition(centre: tuple[float, float], omega: float, a: np.ndarray, b: np.ndarray,
               t: np.ndarray) -> float:
    q, v, acc = _rates(centre, omega, a, b, t)
    return condition_number(regressor(q[:, 1], v, acc).reshape(-1, 8))


@functools.cache
def design(cfg: ExcitationConfig, period_s: float) -> Excitation:
    """The best-conditioned excitation of `candidates` seeded draws, polished (module doc)."""
    n, omega = cfg.harmonics, 2.0 * math.pi / period_s
    t = np.linspace(0.0, period_s, GRID, endpoint=False)
    rng = np.random.default_rng(cfg.seed)
    spread = 1.0 / np.arange(1, n + 1)

    def draw() -> tuple[np.ndarray, np.ndarray]:
        return _fit_limits(cfg, omega, rng.normal(size=(2, n)) * spread, rng.normal(size=(2, n)) * spread, t)

    best = min((draw() for _ in range(cfg.candidates)),
               key=lambda ab: _condition(cfg.centre_rad, omega, *ab, t))
    cond = _condition(cfg.centre_rad, omega, *best, t)
    step = 0.2
    for _ in range(POLISH_STEPS):
        a, b = best
        da, db = rng.normal(size=(2, 2, n)) * step * np.abs(np.concatenate([a, b], 1)).mean()
        trial = _fit_limits(cfg, omega, a + da, b + db, t)
        c = _condition(cfg.centre_rad, omega, *trial, t)
        if c < cond:
            best, cond = trial, c
        else:
            step = max(step * 0.98, 0.01)
    return Excitation(cfg.centre_rad, omega, best[0], best[1], cond)


def checked(cfg: ExcitationConfig, period_s: float) -> Excitation:
    """The design, or ValueError (a config error, one line) if it cannot identify the arm."""
    ex = design(cfg, period_s)
    if not ex.condition <= MAX_CONDITION:
        raise ValueError(f"config key 'trajectory.excitation': the best of {cfg.candidates} excitations has "
                         f"a regressor condition number of {ex.condition:.3g} (more than {MAX_CONDITION:g}): "
                         "too little excitation to identify the arm; raise harmonics, amplitude_rad, "
                         "max_speed_rad_s or max_accel_rad_s2")
    return ex


@kernel()
def joint_point(e: np.ndarray, t: float) -> tuple[float, float]:
    """(q1, q2) at time t of the series packed in e (Excitation.packed)."""
    omega, n = e[0], int(e[1])
    q1, q2 = e[2], e[3]
    for i in range(n):
        w = (i + 1) * omega * t
        s, c = math.sin(w), math.cos(w)
        q1 += e[4 + i] * s + e[4 + n + i] * c
        q2 += e[4 + 2 * n + i] * s + e[4 + 3 * n + i] * c
    return q1, q2
