"""Gaussian radial-basis nets of eqs. (23), (26)-(28), evaluated and adapted in place.

ξ_j(x) = exp(−‖x − c_j‖² / σ_j²). Expanding the square,
    −‖x − c_j‖²/σ_j² = (2 c_j/σ_j²)·x − ‖x‖²/σ_j² − ‖c_j‖²/σ_j² = W_j · [x, ‖x‖², 1],
so a whole layer is one matrix-vector product and one exp into preallocated arrays: at
these sizes (m ≤ ~100, d ≤ ~10) the cost of a numpy call, not the arithmetic, is what
counts, and two calls are the fewest there can be. Inputs and centres are O(1) in the
controller's scaled coordinates, so the expansion loses no useful precision.

Several nets that share one input (F̂ and Ĝ share ζ, each with its own centres) are
stacked into one layer; `RBFWeights` holds the output weights θ of one net (one row
per joint) with the update of (39)-(41) and the projection onto Ω_θ.
"""

from __future__ import annotations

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
        self.x = np.zeros(d + 2)   # [x, ‖x‖², 1]: callers write x into x[:d], then activate()
        self.x[d + 1] = 1.0
        self.out = np.zeros(m)

    def activate(self) -> np.ndarray:
        """ξ(x) for the input already written into self.x[:d]; into self.out (returned)."""
        x, d = self.x, self.d
        v = x[:d]
        x[d] = float(v @ v)
        np.dot(self._w, x, out=self.out)
        # rounding can lift a neuron sitting exactly on its centre a hair above 0
        np.minimum(self.out, 0.0, out=self.out)
        return np.exp(self.out, out=self.out)


class RBFWeights:
    """θ (2 × m) of one net: output θ ξ, update θ ← (1 − ℓ)θ + a ⊗ ξ, projection ‖θ_i‖ ≤ M."""

    def __init__(self, m: int, bound: float) -> None:
        self.theta = np.zeros((2, m))
        self.bound2 = bound * bound
        self.y = np.zeros(2)
        self.a = np.zeros((2, 1))   # per-joint step size × error signal of the update
        self._outer = np.zeros((2, m))
        self._n2 = np.zeros(2)
        self._flat = self.theta.reshape(-1)   # a view: ‖θ‖² in one dot

    def output(self, xi: np.ndarray) -> np.ndarray:
        """θ ξ into self.y (returned)."""
        return np.dot(self.theta, xi, out=self.y)

    def update(self, xi: np.ndarray, keep: float) -> None:
        """θ ← keep·θ + a ⊗ ξ with a = self.a (set by the caller), then the projection."""
        th = self.theta
        np.multiply(self.a, xi, out=self._outer)
        if keep != 1.0:
            np.multiply(th, keep, out=th)
        np.add(th, self._outer, out=th)
        # each row's ‖θ_i‖² ≤ ‖θ‖²: one dot decides that no row needs projecting (the usual case,
        # weights well inside the ball) at a third of the cost of the per-row norms
        if float(self._flat @ self._flat) <= self.bound2:
            return
        np.einsum("ij,ij->i", th, th, out=self._n2)
        for i in (0, 1):
            n2 = float(self._n2[i])
            if n2 > self.bound2:
                th[i] *= (self.bound2 / n2) ** 0.5
