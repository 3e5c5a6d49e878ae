"""Gaussian radial-basis nets of eqs. (23), (26)-(28), evaluated and adapted in place.

ξ_j(x) = exp(−‖x − c_j‖² / σ_j²);  y_i = θ_i · ξ;  θ_i ← (1 − ℓ) θ_i + a_i ξ, then θ_i is
projected onto ‖θ_i‖₂ ≤ bound (the update of (39)-(41) and the projection onto Ω_θ).

The loops are compiled with numba when this module is imported (explicit signatures, so
nothing compiles inside the loop; `cache=True`: compiled once per machine, then loaded from
__pycache__). The arrays passed must be C-contiguous float64, as the classes below
preallocate them. At these sizes (m ≤ ~100, d ≤ ~10) the arithmetic is a few hundred
nanoseconds and what counts is the number of calls from Python: a numpy call costs 1-2 µs
inside the 1 kHz cycle, a compiled loop the same, and numpy needs four to ten of them where
one loop does the whole job (BENCHMARKS.md, bench/README.md). The kernels are plain loops
over preallocated arrays, in a fixed order: bit-identical from run to run.

Several nets that share one input (F̂ and Ĝ share ζ, each with its own centres) are
stacked into one layer; `RBFWeights` holds the output weights of those nets, two rows (one
per joint) for each, and row pair j reads only net j's block of ξ.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from numeric.jit import kernel


@kernel("void(f8[:, ::1], f8[::1], f8[::1], f8[::1])")
def _activate(centres: np.ndarray, inv_w2: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    m, d = centres.shape
    for j in range(m):
        s = 0.0
        for i in range(d):
            dx = x[i] - centres[j, i]
            s += dx * dx
        out[j] = math.exp(-s * inv_w2[j])


@kernel("void(f8[:, ::1], f8[::1], f8[::1])")
def _output(theta: np.ndarray, xi: np.ndarray, y: np.ndarray) -> None:
    rows, m = theta.shape
    for r in range(rows):
        base = (r // 2) * m
        s = 0.0
        for i in range(m):
            s += theta[r, i] * xi[base + i]
        y[r] = s


@kernel("void(f8[:, ::1], f8[::1], f8[::1], f8, f8[::1])")
def _update(theta: np.ndarray, xi: np.ndarray, a: np.ndarray, keep: float, bound2: np.ndarray) -> None:
    rows, m = theta.shape
    for r in range(rows):
        base = (r // 2) * m
        ar = a[r]
        n2 = 0.0
        for i in range(m):
            v = keep * theta[r, i] + ar * xi[base + i]
            theta[r, i] = v
            n2 += v * v
        b2 = bound2[r // 2]
        if n2 > b2:
            shrink = (b2 / n2) ** 0.5
            for i in range(m):
                theta[r, i] *= shrink


@kernel("f8(f8[::1], i8, i8)")
def _norm2(xi: np.ndarray, start: int, stop: int) -> float:
    s = 0.0
    for i in range(start, stop):
        s += xi[i] * xi[i]
    return s


class RBFLayer:
    """m Gaussian neurons over a d-dimensional input; `activate` allocates nothing."""

    def __init__(self, centres: np.ndarray, widths: np.ndarray) -> None:
        c = np.ascontiguousarray(centres, dtype=float)
        m, d = c.shape
        w = np.broadcast_to(np.asarray(widths, dtype=float), (m,))
        if np.any(w <= 0.0):
            raise ValueError("RBF widths must be > 0")
        self.centres = c
        self.widths = np.array(w)
        self.d = d
        self._inv_w2 = 1.0 / (self.widths * self.widths)
        self._x = np.zeros(d)
        self.out = np.zeros(m)

    def activate(self, x: Sequence[float], out: np.ndarray | None = None) -> np.ndarray:
        """ξ(x) for the d floats x, into `out` (default self.out), which is returned."""
        xs = self._x
        xs[:] = x
        if out is None:
            out = self.out
        _activate(self.centres, self._inv_w2, xs, out)
        return out


class RBFWeights:
    """θ of n nets whose outputs read one stacked ξ = [ξ_1, …, ξ_n] (m each).

    `theta` is (2n × m): rows 2j, 2j+1 are net j's weights for joint 1, 2 and read ξ_j.
    `nets[j]` views net j's θ rows and outputs. The caller sets `a` (per-row step size ×
    error signal) before `update`."""

    def __init__(self, m: int, bounds: tuple[float, ...]) -> None:
        n = len(bounds)
        self.m = m
        self.theta = np.zeros((2 * n, m))
        self.y = np.zeros(2 * n)
        self.a = np.zeros(2 * n)
        self._bound2 = np.array([b * b for b in bounds])
        self.nets = [NetView(self.theta[2 * j : 2 * j + 2], self.y[2 * j : 2 * j + 2]) for j in range(n)]

    def output(self, xi: np.ndarray) -> np.ndarray:
        """θ ξ into self.y (returned): [net 1 joint 1, net 1 joint 2, net 2 joint 1, …]."""
        _output(self.theta, xi, self.y)
        return self.y

    def update(self, xi: np.ndarray, keep: float) -> None:
        """θ_i ← keep·θ_i + a_i ξ_(net of i), then each row onto its net's ball."""
        _update(self.theta, xi, self.a, keep, self._bound2)

    def block_norm2(self, xi: np.ndarray, j: int) -> float:
        """‖ξ_j‖², net j's block of a stacked ξ."""
        return _norm2(xi, j * self.m, (j + 1) * self.m)


class NetView:
    """One net's θ (2 × m view into its RBFWeights) and its outputs y (2, a view)."""

    def __init__(self, theta: np.ndarray, y: np.ndarray) -> None:
        self.theta = theta
        self.y = y
