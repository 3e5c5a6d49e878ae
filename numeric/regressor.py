"""The regressor of the planar two-link arm's base parameters: τ = Y(q, q̇, q̈) θ.

θ = [a1, a2, a3, b, B1, B2, Fc1, Fc2] (PARAMETERS), the `model` section's numbers in its
`base` form (configs/schema.py ModelConfig; controller/nominal.py): M11 = a1 + 2b cos q2,
M12 = M21 = a2 + b cos q2, M22 = a3, Ĉ from M's Christoffel symbols, viscous B and Coulomb
Fc sign(q̇). Linear in θ, so identifying the arm is least squares on Y. Used by the
excitation design (numeric/excitation.py) and `hil identify` (hil/offline/identify.py); pure
numpy over whole arrays, never in the loop.
"""

from __future__ import annotations

import numpy as np

PARAMETERS = ("a1_kgm2", "a2_kgm2", "a3_kgm2", "b_kgm2", "viscous1", "viscous2", "coulomb1", "coulomb2")


def regressor(q2: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Y, shape (n, 2, 8): row [k, j] gives joint j's torque at sample k. q2 (n,), v and a (n, 2)."""
    c, s = np.cos(q2), np.sin(q2)
    v1, v2, a1, a2 = v[:, 0], v[:, 1], a[:, 0], a[:, 1]
    y = np.zeros((len(q2), 2, len(PARAMETERS)))
    y[:, 0, 0] = a1
    y[:, 0, 1] = a2
    y[:, 0, 3] = c * (2.0 * a1 + a2) - s * (2.0 * v1 + v2) * v2
    y[:, 0, 4] = v1
    y[:, 0, 6] = np.sign(v1)
    y[:, 1, 1] = a1
    y[:, 1, 2] = a2
    y[:, 1, 3] = c * a1 + s * v1 * v1
    y[:, 1, 5] = v2
    y[:, 1, 7] = np.sign(v2)
    return y


def condition_number(rows: np.ndarray) -> float:
    """cond of the regressor rows (m, 8) with each column scaled to unit norm: what bounds the
    parameters' relative precision, independent of their units."""
    gram = rows.T @ rows                    # from the 8×8 normal matrix: an SVD of the rows costs 30×
    d = np.sqrt(np.diag(gram))
    if not np.all(d > 0.0):
        return float("inf")
    ev = np.linalg.eigvalsh(gram / np.outer(d, d))
    return float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0.0 else float("inf")
