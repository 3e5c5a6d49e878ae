"""drivers/sr800sim/plant.py: behaviour of the emulator's true SR-800 plant, with numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

import configs
from configs import Config
from drivers.sr800sim.plant import COULOMB, VISCOUS
from drivers.sr800sim.plant import SR800Plant as _Plant

DEFAULTS = configs.load()


def config(**plant) -> Config:
    """Default config with plant keys overridden; `scale` merges into plant.scale."""
    return configs.from_mapping({"plant": plant})


SR800Plant = _Plant.of  # the plant of a config


def run(p: SR800Plant, tau, seconds: float) -> None:
    for _ in range(round(seconds / p.period_s)):
        p.step(tau)


def breakaway(c: Config) -> np.ndarray:
    return np.array(COULOMB) * c.plant.scale.coulomb * c.plant.stiction_ratio


@pytest.mark.parametrize("payload", [0.0, 1.0, 5.0])
@pytest.mark.parametrize("inertia", [0.5, 1.0, 2.0])
def test_mass_matrix_symmetric_positive_definite(payload: float, inertia: float) -> None:
    p = SR800Plant(config(payload_kg=payload, scale={"inertia": inertia}))
    for q2 in np.linspace(-math.pi, math.pi, 721):
        m11, m12, m22 = p.mass_matrix(q2)
        eig = np.linalg.eigvalsh(np.array([[m11, m12], [m12, m22]]))
        assert eig.min() > 0.05


def test_payload_adds_point_mass_inertia() -> None:
    m, l1, l2 = 2.0, DEFAULTS.robot.l1_m, DEFAULTS.robot.l2_m
    bare, loaded = SR800Plant(config(payload_kg=0.0)), SR800Plant(config(payload_kg=m))
    q2 = 0.7
    d11, d12, d22 = (b - a for a, b in zip(bare.mass_matrix(q2), loaded.mass_matrix(q2), strict=True))
    c = math.cos(q2)
    assert d11 == pytest.approx(m * (l1 * l1 + l2 * l2 + 2 * l1 * l2 * c))
    assert d12 == pytest.approx(m * (l2 * l2 + l1 * l2 * c))
    assert d22 == pytest.approx(m * l2 * l2)
    assert bare.mass_matrix(q2)[1] == pytest.approx(0.0918 + 0.0954 * c)  # erratum: M21 = M12


def test_coriolis_makes_mdot_minus_2c_skew() -> None:
    """q̇ᵀ (Ṁ − 2C) q̇ = 0: the Coriolis force does no work."""
    p = SR800Plant(config(payload_kg=1.5))
    rng = np.random.default_rng(3)
    for q2, v1, v2 in rng.uniform(-3, 3, size=(200, 3)):
        eps = 1e-6
        dm = [
            (a - b) / (2 * eps) * v2
            for a, b in zip(p.mass_matrix(q2 + eps), p.mass_matrix(q2 - eps), strict=True)
        ]
        mdot_quad = dm[0] * v1 * v1 + 2 * dm[1] * v1 * v2 + dm[2] * v2 * v2
        c1, c2 = p.coriolis(q2, v1, v2)
        assert mdot_quad - 2 * (c1 * v1 + c2 * v2) == pytest.approx(0.0, abs=1e-6)


def test_frictionless_arm_conserves_energy() -> None:
    """Consistent C: without friction and torque, kinetic energy stays constant."""
    p = SR800Plant(config(q0_rad=[0.0, 0.3], payload_kg=1.0, scale={"viscous": 0.0, "coulomb": 0.0}))
    p.dq[:] = [1.5, -2.0]
    e0 = p.kinetic_energy()
    energies = []
    for _ in range(300):
        p.step([0.0, 0.0])
        energies.append(p.kinetic_energy())
    assert abs(p.q[1] - 0.3) > 0.3  # the elbow really moved, so M(q) changed
    assert max(abs(e - e0) for e in energies) < 1e-3 * e0


def test_passive_decay_to_rest() -> None:
    p = SR800Plant(config(q0_rad=[0.0, 0.0]))
    p.dq[:] = [2.0, -3.0]
    energy = [p.kinetic_energy()]
    for _ in range(2000):
        p.step([0.0, 0.0])
        energy.append(p.kinetic_energy())
    assert all(b <= a for a, b in zip(energy[:-1], energy[1:], strict=True))
    assert energy[-1] == 0.0
    assert p.dq.tolist() == [0.0, 0.0]


def test_rest_stays_exactly_at_rest() -> None:
    c = config()
    p = SR800Plant(c)
    run(p, [0.0, 0.0], 10.0)
    assert p.q.tolist() == list(c.plant.q0_rad)
    assert p.dq.tolist() == [0.0, 0.0]
    assert p.t == pytest.approx(10.0)


def test_below_breakaway_holds_above_moves() -> None:
    c = config()
    fs = breakaway(c)
    held = SR800Plant(c)
    run(held, 0.95 * fs, 1.0)
    assert held.dq.tolist() == [0.0, 0.0]
    assert held.q.tolist() == list(c.plant.q0_rad)
    pushed = SR800Plant(c)
    run(pushed, [1.05 * fs[0], 0.0], 0.2)
    assert pushed.q[0] > list(c.plant.q0_rad)[0] + 1e-4
    assert pushed.dq[0] > 0.0


def test_torque_between_coulomb_and_breakaway_keeps_a_moving_joint_moving() -> None:
    """Karnopp: sticking needs breakaway, sliding only Coulomb: v_ss = (τ − Fc) / B."""
    c = config(q0_rad=[0.0, 0.0])
    fc1 = COULOMB[0] * c.plant.scale.coulomb
    b1 = VISCOUS[0] * c.plant.scale.viscous
    tau = [1.2 * fc1, 0.0]
    from_rest = SR800Plant(c)
    run(from_rest, tau, 1.0)
    assert from_rest.dq.tolist() == [0.0, 0.0]
    moving = SR800Plant(c)
    moving.dq[:] = [0.2, 0.0]
    run(moving, tau, 1.0)
    assert moving.dq[0] == pytest.approx(0.2 * fc1 / b1, rel=0.05)


def test_payload_slows_the_response() -> None:
    moved = []
    for kg in (0.0, 3.0):
        p = SR800Plant(config(payload_kg=kg))
        run(p, [15.0, 0.0], 0.1)
        moved.append(p.q[0] - 1.0)
    assert moved[0] > 1.2 * moved[1] > 0.0


def test_payload_pickup_conserves_momentum() -> None:
    c = config(
        q0_rad=[0.0, 0.5],
        payload_kg=0.0,
        scale={"viscous": 0.0, "coulomb": 0.0},
        payload_change=[{"at_s": 0.0105, "payload_kg": 2.0}],
    )
    p = SR800Plant(c)
    p.dq[:] = [1.0, 0.5]
    run(p, [0.0, 0.0], 0.010)
    m11, m12, m22 = p.mass_matrix(p.q[1])
    momentum = np.array([[m11, m12], [m12, m22]]) @ p.dq
    e_before = p.kinetic_energy()
    p.step([0.0, 0.0])
    assert p.payload_kg == 2.0
    m11, m12, m22 = p.mass_matrix(p.q[1])
    assert np.array([[m11, m12], [m12, m22]]) @ p.dq == pytest.approx(momentum, rel=2e-3)
    assert p.kinetic_energy() < 0.8 * e_before  # gripping is an inelastic collision


def test_scale_inertia_halves_acceleration() -> None:
    dv = []
    for s in (1.0, 2.0):
        p = SR800Plant(
            config(q0_rad=[0.0, 0.0], payload_kg=0.0, scale={"inertia": s, "viscous": 0.0, "coulomb": 0.0})
        )
        p.step([10.0, 4.0])
        dv.append(p.dq.copy())
    assert dv[1] == pytest.approx(dv[0] / 2, rel=1e-3)


def test_scale_viscous_scales_damping() -> None:
    dv = []
    for s in (1.0, 2.0):
        p = SR800Plant(config(q0_rad=[0.0, 0.0], scale={"viscous": s, "coulomb": 0.0}))
        p.dq[:] = [1.0, 0.0]
        p.step([0.0, 0.0])
        dv.append(p.dq - [1.0, 0.0])
    assert dv[1] == pytest.approx(2 * dv[0], rel=0.02)


def test_scale_coulomb_raises_breakaway() -> None:
    tau = [1.2 * breakaway(config())[0], 0.0]
    for s, moves in ((1.0, True), (2.0, False)):
        p = SR800Plant(config(scale={"coulomb": s}))
        run(p, tau, 0.2)
        assert bool(p.dq[0] > 0.0) is moves


def test_disturbance_pulse_acts_at_its_time() -> None:
    c = config(
        disturbance=[{"joint": 2, "kind": "pulse", "start_s": 0.5, "duration_s": 0.1, "amplitude_nm": 20.0}]
    )
    p = SR800Plant(c)
    run(p, [0.0, 0.0], 0.499)
    assert p.dq.tolist() == [0.0, 0.0]
    run(p, [0.0, 0.0], 0.05)
    assert p.dq[1] > 0.1
    assert p.disturbance(0.55) == (0.0, 20.0)
    assert p.disturbance(0.61) == (0.0, 0.0)


def test_disturbance_sine_value() -> None:
    p = SR800Plant(
        config(
            disturbance=[
                {
                    "joint": 1,
                    "kind": "sine",
                    "start_s": 1.0,
                    "duration_s": None,
                    "amplitude_nm": 3.0,
                    "freq_hz": 2.0,
                }
            ]
        )
    )
    assert p.disturbance(0.9) == (0.0, 0.0)
    assert p.disturbance(1.125)[0] == pytest.approx(3.0)
    assert p.disturbance(100.375)[0] == pytest.approx(-3.0)


@pytest.mark.parametrize(
    "bad",
    [
        {"joint": 3, "amplitude_nm": 1.0},
        {"joint": 1, "kind": "step", "amplitude_nm": 1},
        {"joint": 1, "kind": "sine", "amplitude_nm": 1.0},
        {"joint": 1},
    ],
)
def test_bad_disturbance_is_rejected(bad: dict) -> None:
    with pytest.raises(ValueError, match=r"plant\.disturbance\[0\]"):
        SR800Plant(config(disturbance=[bad]))


def test_hard_stop_holds() -> None:
    c = config()
    stop = c.plant.hard_stop_rad[0]
    p = SR800Plant(c)
    peak = -math.inf
    for _ in range(3000):
        p.step([40.0, 0.0])
        peak = max(peak, p.q[0])
    assert peak == stop
    assert p.q[0] == stop
    assert p.dq[0] == 0.0
    assert abs(p.q[1]) <= c.plant.hard_stop_rad[1]


def test_bit_identical_reruns() -> None:
    taus = np.random.default_rng(7).uniform(-30, 30, size=(2000, 2))

    def trace() -> np.ndarray:
        p = SR800Plant(
            config(
                disturbance=[
                    {
                        "joint": 1,
                        "kind": "sine",
                        "start_s": 0.2,
                        "duration_s": 1.0,
                        "amplitude_nm": 2.0,
                        "freq_hz": 3.0,
                    }
                ]
            )
        )
        out = np.empty((len(taus), 4))
        for i, tau in enumerate(taus):
            p.step(tau)
            out[i] = (*p.q, *p.dq)
        return out

    assert np.array_equal(trace(), trace())


def test_energy_balance_with_viscous_friction_only() -> None:
    """Work by τ = ΔKE + ∫ q̇ᵀ B q̇ dt, within the integrator's tolerance."""
    c = config(q0_rad=[0.0, 0.4], payload_kg=1.0, substeps=1, scale={"coulomb": 0.0})
    p = SR800Plant(c)
    b = np.array(VISCOUS) * c.plant.scale.viscous
    h = 1e-4
    e0, work, dissipated = p.kinetic_energy(), 0.0, 0.0
    for k in range(20000):
        tau = np.array([12.0 * math.sin(2.0 * k * h), 6.0 * math.cos(3.0 * k * h)])
        q, v = p.q.copy(), p.dq.copy()
        p.step(tau, h)
        work += tau @ (p.q - q)
        dissipated += 0.5 * h * (b @ (v * v) + b @ (p.dq * p.dq))
    assert work > 1.0
    assert work == pytest.approx(p.kinetic_energy() - e0 + dissipated, rel=5e-3)


def test_start_outside_the_hard_stops_is_rejected() -> None:
    with pytest.raises(ValueError, match="q0_rad"):
        SR800Plant(config(q0_rad=[0.0, 3.0]))


def test_strong_friction_stops_without_reversing() -> None:
    """Coulomb 20×: friction changes speed by more than the stick band per substep."""
    p = SR800Plant(config(q0_rad=[0.0, 0.0], scale={"coulomb": 20.0}))
    p.dq[:] = [2.0, -3.0]
    signs = np.sign(p.dq)
    for _ in range(500):
        p.step([0.0, 0.0])
        assert np.all(np.sign(p.dq) * signs >= 0.0)
    assert p.dq.tolist() == [0.0, 0.0]
