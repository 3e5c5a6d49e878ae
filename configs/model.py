"""Is the configured model an arm? Its mass matrix must be positive definite over the workspace.

A controller inverts M̂ every cycle (DTSMNAC, computed torque) and PID's tuning reads its
diagonal: a model that is not positive definite somewhere on joint 2's range gives a torque
of the wrong sign there, so it is refused when the config is loaded, not found mid-run. For
`form: paper` (row 2 not symmetric) the test is on M̂'s symmetric part, which is what
xᵀ M̂ x > 0 needs.
"""

from __future__ import annotations

import math

from configs.schema import ModelConfig

GRID = 1441   # points over joint 2's range; the extremes of cos q2 are added exactly


def smallest_eigenvalue(model: ModelConfig, q2: float) -> float:
    """The smallest eigenvalue of the symmetric part of M̂(q2), kg·m²."""
    c = math.cos(q2)
    m11 = model.a1_kgm2 + 2.0 * model.b_kgm2 * c
    m12 = model.a2_kgm2 + model.b_kgm2 * c
    m21 = model.m21_kgm2[0] + model.m21_kgm2[1] * c if model.form == "paper" else m12
    m22 = model.a3_kgm2
    r = 0.5 * (m12 + m21)
    return 0.5 * (m11 + m22) - math.hypot(0.5 * (m11 - m22), r)


def mass_matrix_problem(model: ModelConfig, q2_range: tuple[float, float]) -> str | None:
    """What is wrong with M̂ over q2 in q2_range, or None."""
    lo, hi = q2_range
    poses = [lo + (hi - lo) * i / (GRID - 1) for i in range(GRID)]
    poses += [k * math.pi for k in range(math.ceil(lo / math.pi), math.floor(hi / math.pi) + 1)]
    worst = min(poses, key=lambda q2: smallest_eigenvalue(model, q2))
    lam = smallest_eigenvalue(model, worst)
    if lam > 0.0:
        return None
    return (f"the mass matrix is not positive definite at q2 = {worst:.3f} rad (smallest eigenvalue "
            f"{lam:.4g} kg·m², joints[1].position_limit_rad is the workspace): check a1/a2/a3/b_kgm2"
            + (" and m21_kgm2" if model.form == "paper" else ""))
