"""Planar two-link kinematics of the SR-800's horizontal joints (Fig. 2's kinematic stage).

Convention: q1 from the base x axis, q2 relative to link 1 (both counter-clockwise),
tip (x, y) = l1 (cos q1, sin q1) + l2 (cos(q1+q2), sin(q1+q2)). Plain floats; `forward`,
`elbow_cosine` and `angles` are also called from compiled code (the reference's per-cycle
fill), so they are kernel helpers: Python where the ahead-of-time module is built, numba's
otherwise.
"""

from __future__ import annotations

import math

from numeric.jit import kernel


@kernel()
def forward(q1: float, q2: float, l1: float, l2: float) -> tuple[float, float]:
    """Tip position (m) of joint angles (rad)."""
    a = q1 + q2
    return l1 * math.cos(q1) + l2 * math.cos(a), l1 * math.sin(q1) + l2 * math.sin(a)


@kernel()
def elbow_cosine(x: float, y: float, l1: float, l2: float) -> float:
    """cos q2 of the pose reaching (x, y): in [-1, 1] exactly where (x, y) is reachable."""
    return (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)


@kernel()
def angles(x: float, y: float, c2: float, l1: float, l2: float, elbow: float) -> tuple[float, float]:
    """The joint angles reaching (x, y), given its elbow cosine c2 (reachable: |c2| <= 1)."""
    q2 = math.copysign(math.acos(c2), elbow)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * c2)
    return q1, q2


def inverse(x: float, y: float, l1: float, l2: float, elbow: int) -> tuple[float, float]:
    """Joint angles reaching (x, y); elbow = sign of q2 (+1 or -1). ValueError if unreachable."""
    c2 = elbow_cosine(x, y, l1, l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"point ({x:.4f}, {y:.4f}) m is outside the workspace of links {l1} + {l2} m")
    return angles(x, y, c2, l1, l2, elbow)


def jacobian(q1: float, q2: float, l1: float, l2: float) -> tuple[float, float, float, float]:
    """∂(x, y)/∂(q1, q2) row-major (J11, J12, J21, J22): maps joint errors to tip errors."""
    a = q1 + q2
    s1, c1, sa, ca = math.sin(q1), math.cos(q1), math.sin(a), math.cos(a)
    return -l1 * s1 - l2 * sa, -l2 * sa, l1 * c1 + l2 * ca, l2 * ca
