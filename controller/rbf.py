"""Gaussian radial-basis nets of eqs. (23), (26)-(28): their arrays and their compiled loops.

ξ_j(x) = exp(−‖x − c_j‖² / σ_j²);  y_i = θ_i · ξ;  θ_i ← (1 − ℓ) θ_i + a_i ξ, then θ_i is
projected onto ‖θ_i‖₂ ≤ bound (the update of (39)-(41) and the projection onto Ω_θ).

The loops are numba kernels (numeric/jit.py) that DTSMNAC's compiled step calls; at these
sizes (m ≤ ~100, d ≤ ~10) the arithmetic is a few hundred nanoseconds, where numpy needed
four to ten calls of 1-2 µs each inside the 1 kHz cycle. They are plain loops in a fixed
order over preallocated arrays: bit-identical from run to run.

Several nets that share one input (F̂ and Ĝ share ζ, each with its own centres) are
stacked into one layer; `RBFWeights` holds the output weights of those nets, two rows (one
per joint) for each, and row pair j reads only net j's block of ξ.
"""

from __future__ import annotations

import math

import numpy as np

from numeric.jit import kernel


@kernel()
def activate(table: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """ξ(x) into out; table = [centres | 1/σ²], one row per neuron."""
    m, d = table.shape[0], table.shape[1] - 1
    for j in range(m):
        s = 0.0
        for i in range(d):
            dx = x[i] - table[j, i]
            s += dx * dx
        out[j] = math.exp(-s * table[j, d])


@kernel()
def output(theta: np.ndarray, xi: np.ndarray, y: np.ndarray) -> None:
    """y = θ ξ, row pair j of θ against block j of the stacked ξ."""
    rows, m = theta.shape
    for r in range(rows):
        base = (r // 2) * m
        s = 0.0
        for i in range(m):
            s += theta[r, i] * xi[base + i]
        y[r] = s


@kernel()
def update(theta: np.ndarray, xi: np.ndarray, a: np.ndarray, keep: float, bound2: np.ndarray) -> None:
    """θ_i ← keep·θ_i + a_i ξ_(net of i), then row i onto ‖θ_i‖² ≤ bound2[net of i]."""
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


@kernel()
def norm2(xi: np.ndarray, start: int, stop: int) -> float:
    """‖ξ[start:stop]‖²."""
    s = 0.0
    for i in range(start, stop):
        s += xi[i] * xi[i]
    return s


class RBFLayer:
    """m Gaussian neurons over a d-dimensional input, held as the table `activate` reads."""

    def __init__(self, centres: np.ndarray, widths: np.ndarray, table: np.ndarray | None = None) -> None:
        """`table`: the (m × d+1) array to hold it in (a controller's arena part); new if None."""
        c = np.asarray(centres, dtype=float)
        m, d = c.shape
        w = np.broadcast_to(np.asarray(widths, dtype=float), (m,))
        if np.any(w <= 0.0):
            raise ValueError("RBF widths must be > 0")
        self.table = np.empty((m, d + 1)) if table is None else table
        self.table[:, :d] = c
        self.table[:, d] = 1.0 / (w * w)
        self.centres = self.table[:, :d]
        self.widths = np.array(w)
        self.d = d


class RBFWeights:
    """θ of n nets whose outputs read one stacked ξ = [ξ_1, …, ξ_n] (m each).

    `theta` is (2n × m): rows 2j, 2j+1 are net j's weights for joint 1, 2 and read ξ_j;
    `y` their outputs; `bound2` each net's squared ball radius. `nets[j]` views net j's θ
    rows and outputs."""

    def __init__(self, m: int, bounds: tuple[float, ...], theta: np.ndarray | None = None,
                 y: np.ndarray | None = None) -> None:
        """`theta` (2n × m) and `y` (2n): zeroed arrays to hold them in (a controller's arena
        parts); new ones if None."""
        n = len(bounds)
        self.theta = np.zeros((2 * n, m)) if theta is None else theta
        self.y = np.zeros(2 * n) if y is None else y
        self.bound2 = np.array([b * b for b in bounds])
        self.nets = [NetView(self.theta[2 * j : 2 * j + 2], self.y[2 * j : 2 * j + 2]) for j in range(n)]


class NetView:
    """One net's θ (2 × m view into its RBFWeights) and its outputs y (2, a view)."""

    def __init__(self, theta: np.ndarray, y: np.ndarray) -> None:
        self.theta = theta
        self.y = y
