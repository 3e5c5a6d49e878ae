"""Least squares for the arm's base parameters from sampled joint angles and torques.

The pure half of `hil identify` (hil/offline/identify.py reads the logs and writes the profile):
- Zero-phase smoothing and differentiation: q, q̇, q̈ are q convolved with a Gaussian and its
  first and second derivatives (symmetric kernels: no phase lag; differentiating the kernel,
  not the noisy samples). The torque gets the same smoothing, so the filter's small attenuation
  is the same on both sides of τ = Y θ. σ = 0.1874 / cutoff_hz is the Gaussian whose gain is
  −3 dB at the cutoff.
- Rows: a joint's equation at a sample is used where every sample under the kernel was fresh
  and the run was controlling (not at the ends, never on a stale, rejected or stopping sample)
  and where the joint is moving and not within 3σ of a reversal: there Coulomb friction's sign
  switches inside the kernel (and the arm may stick), which the regressor's sign(q̇) does not.
- Weighted least squares: an ordinary fit, then each joint's rows weighted by 1/σ_j² of its
  residual (robust spread, 1.4826 MAD), rows beyond OUTLIER_SIGMAS × σ_j dropped, refitted
  twice. Standard deviations from the weighted residual, widened by the kernel's correlation
  length (smoothed residuals are not independent sample to sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from numeric.regressor import PARAMETERS, condition_number, regressor

SIGMA_PER_CUTOFF = math.sqrt(math.log(2.0) / (2.0 * math.pi ** 2))   # σ·f at −3 dB of a Gaussian
KERNEL_SIGMAS = 4          # kernel half-width, in σ
REVERSAL_SIGMAS = 3.0      # rows this close (in time) to a velocity reversal are left out
OUTLIER_SIGMAS = 4.0
MIN_SPEED_RAD_S = 0.02     # below it a joint is taken as standing (stiction, quantisation)


@dataclass(frozen=True)
class Smoothed:
    """One run's samples after smoothing: per sample k, q, q̇, q̈ and τ (n, 2) and per joint
    whether its equation at k may be used (n, 2)."""

    period_s: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    use: np.ndarray

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Y rows (m, 8), τ (m,), joint index (m,)) of the usable equations."""
        y = regressor(self.q[:, 1], self.v, self.a)
        k, j = np.nonzero(self.use)
        return y[k, j], self.tau[k, j], j


def kernels(sigma: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Gaussian (sum 1) and its first and second derivatives, in samples, scaled so that
    they are exact on a parabola (a derivative of t is 1, a second derivative of t²/2 is 1)."""
    i = np.arange(-KERNEL_SIGMAS * sigma, KERNEL_SIGMAS * sigma + 1, dtype=float)
    g = np.exp(-0.5 * (i / sigma) ** 2)
    g /= g.sum()
    d1 = -i / sigma ** 2 * g
    d2 = (i * i / sigma ** 4 - 1.0 / sigma ** 2) * g
    d1 /= -np.sum(d1 * i)               # Σ h(i) x(k − i) with x = t: −Σ h i
    d2 -= g * np.sum(d2)                # no response to a constant
    d2 /= np.sum(d2 * i * i / 2.0)
    return g, d1, d2


def sigma_samples(cutoff_hz: float, period_s: float) -> int:
    return max(1, round(SIGMA_PER_CUTOFF / cutoff_hz / period_s))


def smooth(q: np.ndarray, tau: np.ndarray, fresh: np.ndarray, period_s: float, cutoff_hz: float) -> Smoothed:
    """q (n, 2) sampled at t_k, tau (n, 2) the torque that acted over [t_k, t_{k+1}], fresh
    (n, 2) which samples may be trusted (a stale one is interpolated over, and no row sees it)."""
    n = len(q)
    sigma = sigma_samples(cutoff_hz, period_s)
    g, d1, d2 = kernels(sigma)
    half = len(g) // 2
    k = np.arange(n)
    qs, vs, acc, ts = (np.zeros((n, 2)) for _ in range(4))
    # q̈ at t_k is the mean acceleration over [t_{k−1}, t_{k+1}]: the mean of the two torques
    tau_mid = np.vstack([tau[:1], 0.5 * (tau[1:] + tau[:-1])])
    trusted = np.all(fresh, axis=1)
    trusted[0] = False
    clean = np.convolve((~trusted).astype(float), np.ones(len(g)), "same") == 0.0 if n >= len(g) \
        else np.zeros(n, dtype=bool)
    clean[:half] = clean[n - half:] = False
    for j in (0, 1):
        good = fresh[:, j]
        x = np.interp(k, k[good], q[good, j]) if good.any() else q[:, j]
        qs[:, j] = np.convolve(x, g, "same")
        vs[:, j] = np.convolve(x, d1, "same") / period_s
        acc[:, j] = np.convolve(x, d2, "same") / period_s ** 2
        ts[:, j] = np.convolve(tau_mid[:, j], g, "same")
    speed, reach = np.abs(vs), REVERSAL_SIGMAS * sigma * period_s * np.abs(acc)
    use = clean[:, None] & (speed >= MIN_SPEED_RAD_S) & (speed >= reach)
    return Smoothed(period_s, qs, vs, acc, ts, use)


@dataclass(frozen=True)
class Fit:
    """θ (PARAMETERS order) with standard deviations, the residual and the regressor's condition."""

    theta: np.ndarray
    std: np.ndarray
    residual_rms_nm: tuple[float, float]     # per joint, of the rows kept
    torque_rms_nm: tuple[float, float]
    condition: float                          # of the weighted, column-scaled regressor
    rows: tuple[int, int]                     # equations kept per joint
    outliers: tuple[int, int]                 # equations dropped as outliers per joint

    def named(self) -> dict[str, tuple[float, float]]:
        return {p: (float(v), float(s)) for p, v, s in zip(PARAMETERS, self.theta, self.std, strict=True)}


def _spread(r: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(r - np.median(r)))) if r.size else 0.0


def fit(y: np.ndarray, tau: np.ndarray, joint: np.ndarray, correlation: float) -> Fit:
    """Weighted least squares with outlier rejection (module doc); correlation = samples per
    independent one in the residual (the smoothing kernel's correlation length)."""
    keep = np.ones(len(tau), dtype=bool)
    w = np.ones(len(tau))
    theta = np.linalg.lstsq(y, tau, rcond=None)[0]
    for _ in range(3):
        r = tau - y @ theta
        sig = [max(_spread(r[keep & (joint == j)]), 1e-12) for j in (0, 1)]
        w = 1.0 / np.array(sig)[joint]
        keep = np.abs(r) * w <= OUTLIER_SIGMAS
        yw, tw = y[keep] * w[keep, None], tau[keep] * w[keep]
        theta = np.linalg.lstsq(yw, tw, rcond=None)[0]
    r = tau - y @ theta
    rw = (r * w)[keep]
    dof = max(int(keep.sum()) - len(theta), 1)
    cov = np.linalg.inv(yw.T @ yw) * float(rw @ rw) / dof * correlation
    per = [keep & (joint == j) for j in (0, 1)]
    return Fit(theta, np.sqrt(np.diag(cov)),
               tuple(float(np.sqrt(np.mean(r[m] ** 2))) if m.any() else math.nan for m in per),
               tuple(float(np.sqrt(np.mean(tau[m] ** 2))) if m.any() else math.nan for m in per),
               condition_number(yw), tuple(int(m.sum()) for m in per),
               tuple(int(((joint == j) & ~keep).sum()) for j in (0, 1)))


def correlation_length(cutoff_hz: float, period_s: float) -> float:
    """Samples per independent one after the smoothing: 1 / Σ g² = 2√π σ for a Gaussian."""
    g, _, _ = kernels(sigma_samples(cutoff_hz, period_s))
    return float(1.0 / np.sum(g * g))
