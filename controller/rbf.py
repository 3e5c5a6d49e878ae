"""Gaussian radial-basis layer of eqs. (23), (26)-(28), evaluated into preallocated arrays.

ξ_j(x) = exp(−‖x − c_j‖² / σ_j²) for m neurons with centres c (m × d) and widths σ (m).
Several nets that share one input (F̂ and Ĝ share ζ, with their own centres c_F, c_G)
are stacked into one layer so one numpy pass serves both: per-call numpy overhead, not
arithmetic, dominates at these sizes.
"""

from __future__ import annotations

import numpy as np


class RBFLayer:
    """m Gaussian neurons over a d-dimensional input; `activate` allocates nothing."""

    def __init__(self, centres: np.ndarray, widths: np.ndarray) -> None:
        self.centres = np.ascontiguousarray(centres, dtype=float)
        m, d = self.centres.shape
        widths = np.broadcast_to(np.asarray(widths, dtype=float), (m,))
        if np.any(widths <= 0.0):
            raise ValueError("RBF widths must be > 0")
        self._neg_inv_w2 = -1.0 / (widths * widths)
        self._diff = np.empty((m, d))
        self._sq = np.empty(m)
        self.out = np.empty(m)

    def activate(self, x: np.ndarray) -> np.ndarray:
        """ξ(x) into self.out (returned)."""
        np.subtract(x, self.centres, out=self._diff)
        np.multiply(self._diff, self._diff, out=self._diff)
        np.sum(self._diff, axis=1, out=self._sq)
        np.multiply(self._sq, self._neg_inv_w2, out=self._sq)
        return np.exp(self._sq, out=self.out)


def project_rows(theta: np.ndarray, bound: float) -> None:
    """Projection onto Ω_θ = {‖θ_i‖₂ ≤ bound} per output row i, in place (paper's ‖θ‖ ≤ M)."""
    for i in range(theta.shape[0]):
        norm = float(np.sqrt(theta[i] @ theta[i]))
        if norm > bound:
            theta[i] *= bound / norm
