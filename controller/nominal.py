"""The controllers' model of the SR-800, eq. (1)-(2), and its discretisation, eqs. (4)-(8).

This is the controllers' prior knowledge of the arm. By default it is the paper's eq. (2) kept
as printed, including the non-symmetric mass matrix (M21 = 0.3340 + 0.3418 cos q2 ≠ M12): the true
plant (the emulator's physics) is symmetric, and the difference is part of the model
uncertainty Δ of eq. (3) that the adaptive terms must absorb. M as printed is still
invertible everywhere (det M ≥ 1.40 for all q2), which is all the controller needs.

Discretisation (paper): q̇(k) = (q(k) − q(k−1))/T0, q̈(k) = (q(k+1) − 2q(k) + q(k−1))/T0², so
    q(k+1) = F(k) + G(k) τ(k) + δ(k),  G = ψ = M⁻¹ T0²,
    F = −ψ f̂(q̇) − α q(k−1) − β q(k),  α = I − M⁻¹ C T0,  β = −2I + M⁻¹ C T0.
ERRATUM (docs/design.md §4): eq. (7) prints F = +ψ f̂ − …; from eq. (1), q̈ = M⁻¹(τ − C q̇ − f),
so the friction enters with a minus sign.

The model's numbers come from the config's `model` section (configs/schema.py ModelConfig),
as one preallocated array of coefficients (`coefficients`) that every kernel here takes first:
the default is eq. (2) as printed; `form: base` (what `hil identify` writes) is the symmetric,
physically consistent arm. Either is the same arithmetic on the same array, so the paper's
defaults give the very floats the printed constants gave.

Plain floats throughout, compiled with numba (numeric/jit.py): DTSMNAC's compiled step calls
these every cycle, and numpy's per-call overhead would dominate 2×2 arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from configs.schema import ModelConfig
from numeric.jit import kernel

# Layout of the coefficient array: M̂ = [[M11_0 + M11_C c, M12_0 + M12_C c], [M21_0 + M21_C c, M22]],
# Ĉ = [[B1 − C_S12 s q̇2, −C_S12 s (q̇1 + q̇2)], [C_S21 s q̇1, B2]], f̂ = FC sign(q̇); c, s = cos, sin q2.
(M11_0, M11_C, M12_0, M12_C, M21_0, M21_C, M22_0, B1, B2, C_S12, C_S21, FC1, FC2, N_COEF) = range(14)


def coefficients(model: ModelConfig) -> np.ndarray:
    """The kernels' coefficient array of a configured model (built once, at a controller's start)."""
    m = np.zeros(N_COEF)
    b = model.b_kgm2
    m21 = model.m21_kgm2 if model.form == "paper" else (model.a2_kgm2, b)
    m[M11_0], m[M11_C], m[M12_0], m[M12_C] = model.a1_kgm2, 2.0 * b, model.a2_kgm2, b
    m[M21_0], m[M21_C], m[M22_0] = m21[0], m21[1], model.a3_kgm2
    m[B1], m[B2] = model.viscous_nms_rad
    m[C_S12], m[C_S21] = b, m21[1]
    m[FC1], m[FC2] = model.coulomb_nm
    return m


@kernel()
def mass_matrix(m: np.ndarray, q2: float) -> tuple[float, float, float, float]:
    """M̂(q), row-major (M11, M12, M21, M22)."""
    c = math.cos(q2)
    return m[M11_0] + m[M11_C] * c, m[M12_0] + m[M12_C] * c, m[M21_0] + m[M21_C] * c, m[M22_0]


@kernel()
def coriolis(m: np.ndarray, q2: float, dq1: float, dq2: float) -> tuple[float, float, float, float]:
    """Ĉ(q, q̇), row-major; its constant diagonal is viscous friction."""
    s = math.sin(q2)
    cs = m[C_S12]
    return m[B1] - cs * s * dq2, -cs * s * (dq1 + dq2), m[C_S21] * s * dq1, m[B2]


@kernel()
def _sign(v: float) -> float:
    """sign() of eq. (19): 0 at exactly 0."""
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@kernel()
def friction(m: np.ndarray, dq1: float, dq2: float) -> tuple[float, float]:
    """f̂(q̇): Coulomb friction."""
    return m[FC1] * _sign(dq1), m[FC2] * _sign(dq2)


@kernel()
def discrete_fg(
    m: np.ndarray, q1: float, q2: float, p1: float, p2: float, t0: float
) -> tuple[float, float, float, float, float, float]:
    """F(k) and G(k) of eqs. (5)-(8) from q(k) = (q1, q2), q(k−1) = (p1, p2), period t0.

    Returns (F1, F2, G11, G12, G21, G22), so that q(k+1) ≈ F + G τ(k).
    """
    m11, m12, m21, m22 = mass_matrix(m, q2)
    inv = 1.0 / (m11 * m22 - m12 * m21)
    i11, i12, i21, i22 = m22 * inv, -m12 * inv, -m21 * inv, m11 * inv
    v1, v2 = (q1 - p1) / t0, (q2 - p2) / t0
    c11, c12, c21, c22 = coriolis(m, q2, v1, v2)
    f1, f2 = friction(m, v1, v2)
    # M⁻¹ (C q̇ + f): with q̇ = (q − p)/T0, −α p − β q = 2q − p − M⁻¹ C (q − p) T0.
    r1 = c11 * v1 + c12 * v2 + f1
    r2 = c21 * v1 + c22 * v2 + f2
    tt = t0 * t0
    return (
        2.0 * q1 - p1 - (i11 * r1 + i12 * r2) * tt,
        2.0 * q2 - p2 - (i21 * r1 + i22 * r2) * tt,
        i11 * tt, i12 * tt, i21 * tt, i22 * tt,
    )


@kernel("UniTuple(f8, 2)(f8[::1], f8, f8, f8, f8, f8)")
def inverse_dynamics(m: np.ndarray, q2: float, dq1: float, dq2: float, ddq1: float,
                     ddq2: float) -> tuple[float, float]:
    """τ = M̂(q) q̈ + Ĉ(q, q̇) q̇ + f̂(q̇) of eq. (1) on the model m (the baselines' law)."""
    m11, m12, m21, m22 = mass_matrix(m, q2)
    c11, c12, c21, c22 = coriolis(m, q2, dq1, dq2)
    f1, f2 = friction(m, dq1, dq2)
    return (m11 * ddq1 + m12 * ddq2 + c11 * dq1 + c12 * dq2 + f1,
            m21 * ddq1 + m22 * ddq2 + c21 * dq1 + c22 * dq2 + f2)
