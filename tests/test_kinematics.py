"""controller/kinematics.py: forward/inverse kinematics agree over the whole reachable workspace,
both elbows."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.kinematics import forward, inverse, jacobian

L1, L2 = 0.45, 0.35


@settings(max_examples=300)
@given(
    r=st.floats(abs(L1 - L2) + 1e-4, L1 + L2 - 1e-4),
    phi=st.floats(-math.pi, math.pi),
    elbow=st.sampled_from([1, -1]),
)
def test_round_trip_cartesian(r: float, phi: float, elbow: int) -> None:
    x, y = r * math.cos(phi), r * math.sin(phi)
    q1, q2 = inverse(x, y, L1, L2, elbow)
    assert math.copysign(1.0, q2) == elbow
    xb, yb = forward(q1, q2, L1, L2)
    assert math.hypot(xb - x, yb - y) < 1e-9


@settings(max_examples=300)
@given(q1=st.floats(-2.5, 2.5), q2=st.floats(0.05, 2.5))
def test_round_trip_joint(q1: float, q2: float) -> None:
    x, y = forward(q1, q2, L1, L2)
    b1, b2 = inverse(x, y, L1, L2, 1)
    assert abs(b2 - q2) < 1e-7
    assert abs(math.remainder(b1 - q1, 2 * math.pi)) < 1e-7


def test_unreachable_raises() -> None:
    with pytest.raises(ValueError, match="outside the workspace"):
        inverse(0.9, 0.0, L1, L2, 1)


def test_jacobian_matches_finite_difference() -> None:
    q1, q2, h = 0.7, 1.3, 1e-6
    j11, j12, j21, j22 = jacobian(q1, q2, L1, L2)
    x0, y0 = forward(q1, q2, L1, L2)
    xa, ya = forward(q1 + h, q2, L1, L2)
    xb, yb = forward(q1, q2 + h, L1, L2)
    assert (xa - x0) / h == pytest.approx(j11, abs=1e-5)
    assert (ya - y0) / h == pytest.approx(j21, abs=1e-5)
    assert (xb - x0) / h == pytest.approx(j12, abs=1e-5)
    assert (yb - y0) / h == pytest.approx(j22, abs=1e-5)
