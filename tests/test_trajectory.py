"""controller/trajectory.py: trajectory: eq. (60) exactly, a true figure-eight, and a smooth
approach."""

import math

import numpy as np
import pytest
from closed_loop import config

from controller.kinematics import forward
from controller.trajectory import JointReference


def _filled(ref: JointReference, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    refs = np.zeros((3, 2))
    approaching = ref.fill(k, refs)
    q, qn, xy = refs
    return q, qn, xy, approaching


def test_ellipse_is_eq_60_as_printed() -> None:
    cfg = config()
    ref = JointReference.of(cfg)
    ref.start(np.array([1.0, 1.0]))
    for k in (2000, 2001, 3333, 7500, 12345, 29999):
        q, qn, xy, approaching = _filled(ref, k)
        assert not approaching
        t = k * 1e-3
        x = 0.30 * math.sin(2 * math.pi * k * 1e-3 / 10)
        y = 0.55 + 0.20 * math.cos(2 * math.pi * k * 1e-3 / 10)
        assert xy == pytest.approx([x, y], abs=1e-12)
        assert forward(*q, 0.45, 0.35) == pytest.approx((x, y), abs=1e-12)
        assert q[1] > 0  # robot.elbow = +1
        t1 = t + 1e-3
        assert forward(*qn, 0.45, 0.35) == pytest.approx(
            (0.30 * math.sin(2 * math.pi * t1 / 10), 0.55 + 0.20 * math.cos(2 * math.pi * t1 / 10)), abs=1e-12
        )


def test_eight_crosses_itself_at_the_centre() -> None:
    ref = JointReference.of(config("trajectory.kind=eight"))
    ts = np.arange(0.0, 10.0, 1e-3)
    pts = np.array([ref.xy(float(t)) for t in ts])
    at_centre = np.nonzero(np.hypot(pts[:, 0], pts[:, 1] - 0.55) < 1e-9)[0]
    assert list(ts[at_centre]) == pytest.approx([2.5, 7.5])
    # a crossing, not a touch: the two passes go through the centre in different directions
    d1 = pts[at_centre[0] + 1] - pts[at_centre[0] - 1]
    d2 = pts[at_centre[1] + 1] - pts[at_centre[1] - 1]
    assert abs(d1[0] * d2[1] - d1[1] * d2[0]) > 1e-7
    assert pts[:, 0].max() == pytest.approx(0.30, abs=1e-6)
    assert pts[:, 1].max() == pytest.approx(0.75, abs=1e-9)
    assert pts[:, 1].min() == pytest.approx(0.35, abs=1e-9)


@pytest.mark.parametrize("kind", ["ellipse", "eight"])
def test_approach_is_smooth_from_the_measured_pose(kind: str) -> None:
    cfg = config(f"trajectory.kind={kind}")
    ref = JointReference.of(cfg)
    q0 = np.array([1.0, 1.0])
    ref.start(q0)
    qs = np.array([_filled(ref, k)[0] for k in range(4000)])
    assert qs[0] == pytest.approx(q0, abs=1e-15)
    assert _filled(ref, 1999)[3] and not _filled(ref, 2000)[3]
    v = np.diff(qs, axis=0) / 1e-3
    a = np.diff(v, axis=0) / 1e-3
    assert np.abs(v[0]).max() < 1e-4          # starts at rest
    # no velocity or acceleration step anywhere: per-ms changes stay at the path's own scale
    assert np.abs(np.diff(v, axis=0)).max() < 5e-3
    assert np.abs(np.diff(a, axis=0)).max() < 0.05
    # q_ref_next is q_ref one cycle later
    assert _filled(ref, 1234)[1] == pytest.approx(_filled(ref, 1235)[0], abs=1e-15)


def test_unreachable_trajectory_is_rejected() -> None:
    with pytest.raises(ValueError, match="outside the workspace"):
        JointReference.of(config("trajectory.amplitude_m=[0.30, 0.40]"))
