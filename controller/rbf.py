"""Gaussian radial-basis nets of eqs. (23), (26)-(28), evaluated and adapted in place.

ξ_j(x) = exp(−‖x − c_j‖² / σ_j²). Expanding the square,
    −‖x − c_j‖²/σ_j² = (2 c_j/σ_j²)·x − ‖x‖²/σ_j² − ‖c_j‖²/σ_j² = W_j · [x, ‖x‖², 1],
so a whole layer is one matrix-vector product and one exp into preallocated arrays: at
these sizes (m ≤ ~100, d ≤ ~10) the cost of a numpy call, not the arithmetic, is what
counts, and two calls are the fewest there can be. Inputs and centres are O(1) in the
controller's scaled coordinates, so the expansion loses no useful precision.

Several nets that share one input (F̂ and Ĝ share ζ, each with its own centres) are
stacked into one layer; `RBFWeights` holds the output weights θ of those nets (one row
per joint each) with the update of (39)-(41) and the projection onto Ω_θ.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class RBFLayer:
    """m Gaussian neurons over a d-dimensional input; `activate` allocates nothing."""

    def __init__(self, centres: np.ndarray, widths: np.ndarray) -> None:
        c = np.ascontiguousarray(centres, dtype=float)
        m, d = c.shape
        w = np.broadcast_to(np.asarray(widths, dtype=float), (m,))
        if np.any(w <= 0.0):
            raise ValueError("RBF widths must be > 0")
        inv = 1.0 / (w * w)
        self.centres = c
        self.d = d
        self._w = np.empty((m, d + 2))
        self._w[:, :d] = 2.0 * c * inv[:, None]
        self._w[:, d] = -inv
        self._w[:, d + 1] = -np.einsum("ij,ij->i", c, c) * inv
        self.x = np.zeros(d + 2)   # [x, ‖x‖², 1]
        self.x[d + 1] = 1.0
        self._v = self.x[:d]       # a view of the input part
        self.out = np.zeros(m)

    def activate(self, x: Sequence[float]) -> np.ndarray:
        """ξ(x) for the d floats x; into self.out (returned).

        ‖x‖² is summed in Python: for d ≤ ~10 that is cheaper than one more numpy call. A
        neuron sitting exactly on its centre may come out a rounding error (~1e-15) above 1;
        nothing depends on ξ ≤ 1 more tightly than that (Ĝ's bound keeps a margin of
        1 − bound_g)."""
        n2 = 0.0
        for v in x:
            n2 += v * v
        xs = self.x
        self._v[:] = x
        xs[self.d] = n2
        np.dot(self._w, xs, out=self.out)
        return np.exp(self.out, out=self.out)


class RBFWeights:
    """θ of one or more nets whose inputs are stacked into one ξ = [ξ_1, …, ξ_n] (m each).

    Net j has two rows (one per joint) that read only its own block of ξ. The nets are held
    as one block-diagonal (2n × n·m) matrix, so all outputs are one dot and all updates one
    pass: at these sizes a numpy call costs more than the zeros it multiplies. `nets[j]`
    views net j's own θ block and outputs. Update θ ← (1 − ℓ)θ + a ⊗ ξ, then the projection
    of each row onto ‖θ_i‖ ≤ bound of its net."""

    def __init__(self, m: int, bounds: tuple[float, ...]) -> None:
        n = len(bounds)
        self.theta = np.zeros((2 * n, n * m))
        self.mask = np.zeros_like(self.theta)   # 1 on each net's own block, 0 elsewhere
        for j in range(n):
            self.mask[2 * j : 2 * j + 2, j * m : (j + 1) * m] = 1.0
        self.y = np.zeros(2 * n)
        self.a = np.zeros((2 * n, 1))   # per-row step size × error signal of the update
        self.a_flat = self.a.reshape(-1)
        self._outer = np.zeros_like(self.theta)
        self._bound2 = [b * b for b in bounds]
        # net j's two rows, flattened (a view: ‖θ_j‖² in one dot; off-block entries are 0)
        self._rows = [self.theta[2 * j : 2 * j + 2].reshape(-1) for j in range(n)]
        self.nets = [NetView(self.theta[2 * j : 2 * j + 2, j * m : (j + 1) * m], self.y[2 * j : 2 * j + 2])
                     for j in range(n)]

    def output(self, xi: np.ndarray) -> np.ndarray:
        """θ ξ into self.y (returned): [net 1 joint 1, net 1 joint 2, net 2 joint 1, …]."""
        return np.dot(self.theta, xi, out=self.y)

    def masked(self, xi: np.ndarray, out: np.ndarray) -> np.ndarray:
        """ξ spread over the rows as the update uses it: row i of net j gets ξ_j, else 0."""
        return np.multiply(self.mask, xi, out=out)

    def update(self, xi_rows: np.ndarray, keep: float) -> None:
        """θ ← keep·θ + a ⊙ ξ_rows (ξ_rows from `masked`, a set by the caller), then the
        projection."""
        th = self.theta
        np.multiply(xi_rows, self.a, out=self._outer)
        if keep != 1.0:
            np.multiply(th, keep, out=th)
        np.add(th, self._outer, out=th)
        # each row's ‖θ_i‖² ≤ its net's ‖θ‖²: one dot per net decides that no row needs
        # projecting (the usual case, weights well inside the ball)
        for j, rows in enumerate(self._rows):
            bound2 = self._bound2[j]
            if float(np.dot(rows, rows)) <= bound2:
                continue
            for i in (2 * j, 2 * j + 1):
                n2 = float(np.dot(th[i], th[i]))
                if n2 > bound2:
                    th[i] *= (bound2 / n2) ** 0.5


class NetView:
    """One net's θ (2 × m view into its RBFWeights) and its outputs y (2, a view)."""

    def __init__(self, theta: np.ndarray, y: np.ndarray) -> None:
        self.theta = theta
        self.y = y
