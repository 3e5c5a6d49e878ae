"""DTSMNAC: discrete-time sliding-mode neuro-adaptive control, paper §3-5, errata: docs/controller.md.

Per cycle k (q(k) measured, τ(k−1) = the torque sent last cycle):
  e(k) = q(k) − q_ref(k),  S(k) = e(k) + λ T0 Σ_{i<k} sat_c(e(i))                  (12)-(13)
  ρ = diag(λ T0 − 1)                                                                (14)
  τ = Ĝ⁻¹ [−F̂ − δ̂ + q_ref⁺ − ρ e − K_d T0 S − η T0 sat(S/φ) + τ_Δ],  τ_Δ = −Δ sat(S/φ)  (25)
  F̂ = θ̂_Fᵀ ξ(ζ), Ĝ = θ̂_Gᵀ ξ_G(ζ), δ̂ = θ̂_δᵀ χ(υ)  on the nominal prior       (26)-(28)
  θ̂_F,i += γ_F c_i ξ,  θ̂_G,i += γ_G c_i ξ_G u_i,  θ̂_δ,i += γ_δ c_i χ             (39)-(41)
  (S_i of the paper replaced by the robust composite signal c_i, see below)

Choices where the paper is silent, ambiguous or wrong (docs/controller.md says why):
- Dead time. On the CiA 402 bus τ(k) acts over [t_{k+1}, t_{k+2}], not [t_k, t_{k+1}] as
  eq. (6) assumes. q(k+1) is predicted with eq. (6) and the torque already on its way,
      q̂(k+1) = F̂(k) + Ĝ(k) τ(k−1) + δ̂(k),
  and (25) is evaluated at k+1 with q̂(k+1), q(k), q_ref(k+2) (extrapolated linearly from
  q_ref(k), q_ref(k+1): an error of T0² q̈_ref ≈ 1e-7 rad, far below one encoder count).
  The nets are evaluated once per cycle, at the step-ahead regressor, and those outputs
  are reused next cycle for the prediction (they describe exactly that transition).
- Zero-order hold. Euler's q̈(k) is, for torque held over each period, exactly the mean
  acceleration of the two periods around t_k: the prediction uses (τ(k−1) + τ(k−2))/2.
  The law's output is sent as is (inverting the mean has an undamped mode at z = −1).
- Encoder quantisation. The one-step law has gain M/T0² (30 N·m per count). q(k), q(k−1)
  in F and the prediction come from a critically damped α-β filter around the model's
  own prediction (observer_hz); S, hence the integral action and the adaptation, use the
  measured q. 30 Hz, not 40: at 40 Hz the loop lives at the slew limit and after ~50 s a
  50 Hz limit cycle on joint 2 grows until the clamp (tests/test_dtsmnac.py).
- Nominal prior and units. F̂ = F_nom + G_nom f, δ̂ = G_nom d (f, d in N·m), Ĝ = diag(1 + g)
  G_nom (g dimensionless): the nets learn torque-like corrections of order 1, not G ≈ 1e-6.
- ζ is the reference, not the measurement: ζ(k) = [q_ref(k+2) − q_mid, q̇_ref(k+2)/v_s],
  the state the torque τ(k) is for. Measured q carries ±½ count of quantisation that never
  repeats; the reference repeats exactly every lap, so what the net learns on one lap it
  applies at the same place on the next (the mismatch F − F_nom is, along the path, a
  function of the reference state to within the tracking error, a few µrad).
- Centres of F̂ and Ĝ default to m points spaced evenly in time along one lap of the
  configured path in ζ-coordinates, widths σ = PATH_OVERLAP × their spacing: each neuron
  is excited once a lap (persistent excitation, so no weight direction drifts unexcited)
  and the net can represent a correction that varies along the lap. Random centres in
  [−1, 1]^d (the paper) leave most of them far from the path and the rest nearly collinear.
- υ = [Ŝ(k+1), S(k)…S(k−n+1), τ(k−1), q_ref(k+2)] (scaled) as in (28); χ uses seeded uniform
  centres in [−1, 1]^d. It is skipped while γ_δ = 0 (its output is then exactly 0).
- Anti-windup of the surface: the sum in (13) integrates e clipped to ±integral_clip
  (1e-4 rad, ~7 counts; tracking errors stay within ±3). After a 1 → 5 kg pick-up the
  joint-1 error reaches ~600 µrad while the slew limit ramps the torque; the unclipped sum
  stores λΣe ≈ e, and S → 0 then forces e through an overshoot of the same size.
- Adaptation (39)-(41) are written for θ̃ = θ* − θ̂. From (38), ΔS = θ̃ᵀξ + …, so the
  estimate moves the other way: θ̂ += γ c ξ (`update_sign` = +1), c the update signal
  (below). Ĝ's regressor u_i is ∂q̂_i/∂g_i of the prediction that c measures: the i-th
  component of M̂⁻¹ τ̄ / accel_scale with τ̄ the mean of the torques ON THE WIRE. (The law's
  wish differs from the wire torque by the slew limit exactly when u is large, in a
  transient, and a gradient on the wish taught Ĝ the wrong sign there.) (40) is
  normalised, γ_G / (1 + u_i² ‖ξ_G‖²), because u swings with the torque while ξ ≤ 1.
- Robust update signal: c = a/(1 + κ a²), a = (s_weight S + composite ν)/s_scale. Linear
  for the ~0.1-1 count mismatch of steady tracking, it falls off as 1/(κ a) for the
  innovations of a transient (a pick-up: tens of counts) that are the response to an
  impulse, not a repeatable mismatch; unnormalised, those taught F̂ near the pick-up a
  torque bias and the Ĝ update went unstable within the pick-up lap.
- σ-modification: θ̂ ← (1 − leakage) θ̂ + Δθ̂, a slow pull toward the prior (zero correction)
  that bounds the weights without persistent excitation; with it and the projection the
  weights stay bounded whatever S does (300 s test).
- Pairing. S(k) measures the torque computed two cycles earlier (one period dead time plus
  the step ahead), so S(k) updates the weights with the regressor of THAT step (a ring of
  `pairing_delay` = 2 regressors), not with the current one.
- Projection onto Ω_θ: after each update every row is projected onto ‖θ_i‖₂ ≤ bound.
  For Ĝ the radius is bound_g/√m: with 0 < ξ_j ≤ 1, |g_i| ≤ ‖θ_G,i‖₂ ‖ξ‖₂ ≤ bound_g < 1,
  so Ĝ = diag(1 + g) G_nom stays invertible (det M̂ ≥ 1.40) whatever the input.
- Separate centres c_G for Ĝ (eq. (27) prints c_F). (58) is garbled: τ_Δ = −Δ sat(S/φ), and
  the η T0 sign(S) of the reaching law is smoothed with the same boundary layer φ.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from configs.schema import DtsmnacConfig
from controller import governor, nominal, rbf
from controller.arena import Arena, part, part2
from controller.base import N_INTERNALS, Controller, ControlTask, Samples
from controller.governor import RecoveryGovernor, governed
from controller.rbf import RBFLayer, RBFWeights
from controller.trajectory import JointReference
from numeric.jit import kernel

PATH_OVERLAP = 1.5   # σ of path-placed neurons, in units of the spacing of their centres

def path_centres(task: ControlTask, m: int, qc: tuple[float, float], vs: float) -> np.ndarray:
    """m points of ζ = [q − q_mid, q̇ / v_s] evenly spaced in time along one lap of the path."""
    ref = JointReference(task.trajectory, task.robot, task.period_s)
    period, h = ref.period_s, 1e-4
    out = np.empty((m, 4))
    for j in range(m):
        t = period * j / m
        a1, a2 = ref.q_traj(t - h)
        b1, b2 = ref.q_traj(t + h)
        c1, c2 = ref.q_traj(t)
        out[j] = (c1 - qc[0], c2 - qc[1], (b1 - a1) / (2 * h * vs), (b2 - a2) / (2 * h * vs))
    return out


def _centres(given: Any, default: np.ndarray, key: str) -> np.ndarray:
    if given is None:
        return default
    c = np.asarray(given, dtype=float)
    if c.shape != default.shape or not np.all(np.isfinite(c)):
        raise ValueError(f"controller.dtsmnac.{key}: must be {default.shape[0]} × "
                         f"{default.shape[1]} numbers (neurons × regressor size)")
    return c


def _width(given: float | None, centres: np.ndarray) -> float:
    """σ: as given, or PATH_OVERLAP × the mean distance between consecutive centres."""
    if given is not None:
        return float(given)
    step = np.linalg.norm(np.diff(np.vstack([centres, centres[:1]]), axis=0), axis=1)
    return PATH_OVERLAP * float(np.mean(step)) if step.size and np.mean(step) > 0 else 1.0


# Layout of the constants array the compiled step reads (DTSMNAC._c); pairs are joint 1, 2.
(_LAM, _RHO, _KDT, _ROB, _PHI, _LIM, _QC) = (0, 2, 4, 6, 8, 10, 12)   # two each
(_T0, _INV_ACCEL, _INV_VEL, _INV_T0_2, _ALPHA, _BETA, _SIGNAL, _KAPPA, _GAMMA_F, _GAMMA_G,
 _GAMMA_D, _KEEP, _S_WEIGHT, _COMPOSITE, _CLIP, _S_SCALE, _TORQUE_SCALE, _ADAPT, _DELAY,
 _USE_DELTA, _HISTORY) = range(14, 35)
_BOUND2_FG, _BOUND2_D = 35, 37   # the squared ball radii of F̂, Ĝ (two) and δ̂ (one)
_MU = 38                          # reaching-law memory μ, two
_STATE_ZETA = 40                  # 1: ζ is the predicted measured state, 0: the reference
_N_CONST = 41
# Layout of the state array (DTSMNAC._st): the α-β filter [q(k−1), q̂(k|k−1)], Σ clip(e) T0,
# τ(k−2), Ĝ's regressor u, the update's per-row step sizes a (F̂, Ĝ: four; δ̂: two), ζ, then
# υ and the surface history S(k−1)…S(k−n) (newest first), whose sizes depend on n.
_EST, _SUM, _TAU_PREV, _U, _A_FG, _A_D, _ZETA, _UPS = 0, 4, 6, 8, 10, 14, 16, 20
# The parts of the arena (DTSMNAC._arena, controller/arena.py) the compiled cycle cuts out of
# it: every array of the law, and the recovery governor's buffer.
(_P_C, _P_MODEL, _P_ST, _P_OUT, _P_ZETA_TABLE, _P_FG_THETA, _P_FG_Y, _P_RING_XI, _P_UPS_TABLE,
 _P_D_THETA, _P_D_Y, _P_RING_CHI, _P_GOVERNOR) = range(13)


@kernel()
def _ups_size(n: int) -> int:
    """Length of υ with a history of n surfaces: Ŝ(k+1), S(k)…S(k−n+1), τ(k−1), q_ref(k+2)."""
    return 2 * (n + 1) + 4


class DTSMNAC(Controller):
    """The paper's controller with the nominal model as prior and a one-step-ahead law.

    The arrays live here, as parts of one arena; one compiled call (`_cycle`) does a whole
    cycle on them, the governed reference included."""

    name = "dtsmnac"

    def __init__(self, params: DtsmnacConfig, task: ControlTask) -> None:
        super().__init__()
        self.params = p = params
        self.t0 = t0 = task.period_s
        m, md, n = p.neurons, p.neurons_delta, p.history
        self.m, self.n = m, n
        self._qc = task.mid_pose()
        rng = np.random.default_rng(p.seed)
        drawn = rng.uniform(-1.0, 1.0, size=(md, _ups_size(n)))
        cd = _centres(p.centres_delta, drawn, "centres_delta")
        if p.centres_on_path:
            default_f = default_g = path_centres(task, m, self._qc, p.velocity_scale)
        else:   # the paper's: seeded uniform in [−1, 1]^4, drawn after δ̂'s
            default_f, default_g = rng.uniform(-1.0, 1.0, size=(2, m, 4))
        cf = _centres(p.centres_f, default_f, "centres_f")
        cg = _centres(p.centres_g, default_g, "centres_g")
        widths = np.r_[np.full(m, _width(p.sigma_f, cf)), np.full(m, _width(p.sigma_g, cg))]
        model = nominal.coefficients(task.model)
        depth = max(p.pairing_delay, 1)
        arena = Arena([(_N_CONST,), model.shape, (_UPS + _ups_size(n) + 2 * n,), (4 + N_INTERNALS,),
                       (2 * m, cf.shape[1] + 1), (4, m), (4,), (depth, 2 * m),
                       (md, cd.shape[1] + 1), (2, md), (2,), (depth, md), (governor.SIZE,)])
        self._arena = arena.buffer
        (self._c, self._model, self._st, self._out, zeta_table, fg_theta, fg_y, self._ring_xi,
         ups_table, d_theta, d_y, self._ring_chi, governor_buffer) = arena.parts
        self._zeta_net = RBFLayer(np.vstack([cf, cg]), widths, zeta_table)
        self._ups_net = RBFLayer(cd, np.full(md, p.sigma_delta), ups_table)
        self._fg = RBFWeights(m, (p.bound_f, p.bound_g / math.sqrt(m)), fg_theta, fg_y)   # F̂ and Ĝ
        self._d = RBFWeights(md, (p.bound_delta,), d_theta, d_y)                           # δ̂
        self.net_f, self.net_g = self._fg.nets
        self.net_d = self._d.nets[0]
        self._weights = np.zeros(4 * m + 2 * md)
        # _ring_xi: [ξ_F, ξ_G] of the past steps; _ring_chi: χ of the past steps
        self._c[:] = self._constants(p, task.torque_limit_nm, t0)
        self._model[:] = model
        self._est = self._st[_EST : _EST + 4]
        # tau, s and internals as views of one array: the step writes them in one call
        self.tau, self.s, self.internals = self._out[:2], self._out[2:4], self._out[4:]
        self.update_sign = 1.0   # +1: θ̂ moves opposite to (39)-(41)'s θ̃ (derived from (38))
        self.governor = RecoveryGovernor.of(p, t0, governor_buffer)
        self.reset(np.zeros(2))

    def _constants(self, p: DtsmnacConfig, limit: tuple[float, float], t0: float) -> np.ndarray:
        """Every constant of the law, precomputed as the step uses it (the same floats)."""
        c = np.zeros(_N_CONST)
        for j in range(2):
            c[_LAM + j] = p.lambda_[j]
            c[_RHO + j] = p.lambda_[j] * t0 - 1.0
            c[_KDT + j] = (1.0 - p.reaching_memory[j]) * p.kd[j] * t0
            c[_MU + j] = p.reaching_memory[j]
            c[_ROB + j] = p.eta[j] * t0 + p.delta[j]
            c[_PHI + j] = p.phi[j]
            c[_LIM + j] = limit[j]
            c[_QC + j] = self._qc[j]
        th = math.exp(-2.0 * math.pi * p.observer_hz * t0)
        c[_T0] = t0
        c[_INV_ACCEL] = 1.0 / (t0 * t0 * p.accel_scale)
        c[_INV_VEL] = 1.0 / (t0 * p.velocity_scale)
        c[_INV_T0_2] = 1.0 / (t0 * t0)
        c[_ALPHA], c[_BETA] = 1.0 - th * th, (1.0 - th) ** 2
        c[_KAPPA], c[_GAMMA_F], c[_GAMMA_G], c[_GAMMA_D] = (
            p.kappa, p.gamma_f, p.gamma_g, p.gamma_delta)
        c[_KEEP] = 1.0 - p.leakage
        c[_S_WEIGHT], c[_COMPOSITE], c[_CLIP] = p.s_weight, p.composite, p.integral_clip
        c[_S_SCALE], c[_TORQUE_SCALE] = p.s_scale, p.torque_scale
        c[_ADAPT] = 1.0 if p.adapt else 0.0
        c[_DELAY] = p.pairing_delay
        c[_USE_DELTA] = 1.0 if p.gamma_delta > 0.0 else 0.0   # else δ̂ is exactly 0
        c[_HISTORY] = p.history
        c[_STATE_ZETA] = 1.0 if p.regressor == "state" else 0.0
        c[_BOUND2_FG : _BOUND2_FG + 2] = self._fg.bound2
        c[_BOUND2_D] = self._d.bound2[0]
        return c

    @property
    def update_sign(self) -> float:
        """+1 or −1: the direction the estimate moves for a positive update signal."""
        return self._update_sign

    @update_sign.setter
    def update_sign(self, sign: float) -> None:
        self._update_sign = float(sign)
        self._c[_SIGNAL] = self._update_sign / self.params.s_scale

    # -- state ------------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> None:
        for nets in (self._fg, self._d):
            nets.theta[:] = 0.0
            nets.y[:] = 0.0
        self._ring_xi[:] = 0.0
        self._ring_chi[:] = 0.0
        self._k = 0
        self._st[:] = 0.0
        q1, q2 = float(q0[0]), float(q0[1])
        self._est[:] = (q1, q2, q1, q2)   # filtered q(k−1), prediction q̂(k|k−1)
        self._out[:] = 0.0
        self.governor.reset()

    def weights(self) -> np.ndarray:
        """[θ_F, θ_G, θ_δ] flattened row by row (joint 1 then joint 2)."""
        m, w = self.m, self._weights
        w[: 4 * m] = self._fg.theta.reshape(-1)
        w[4 * m :] = self._d.theta.reshape(-1)
        return w

    # -- one cycle --------------------------------------------------------------------
    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        _cycle(self._arena, self._k, q, q_ref, q_ref_next, tau_last, samples.age)
        self._k += 1
        return self.tau


@kernel()
def _sat(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@kernel()
def fill_upsilon(c: np.ndarray, st: np.ndarray, hs1: float, hs2: float, s1: float, s2: float,
                 u1: float, u2: float, w1: float, w2: float) -> None:
    """υ(k) = [Ŝ(k+1), S(k)…S(k−n+1), τ(k−1), q_ref(k+2) − q_mid], scaled: χ's input, into
    the state array after _UPS (the history S(k−1)… follows it)."""
    ss, ts = c[_S_SCALE], c[_TORQUE_SCALE]
    n = int(c[_HISTORY])
    d = _ups_size(n)
    y, sh = st[_UPS : _UPS + d], st[_UPS + d :]
    y[0], y[1], y[2], y[3] = hs1 / ss, hs2 / ss, s1 / ss, s2 / ss
    for j in range(n - 1):
        y[4 + 2 * j], y[5 + 2 * j] = sh[2 * j] / ss, sh[2 * j + 1] / ss
    i = d - 4
    y[i], y[i + 1], y[i + 2], y[i + 3] = u1 / ts, u2 / ts, w1, w2


@kernel()
def _adapt(c: np.ndarray, st: np.ndarray, xi: np.ndarray, fg_theta: np.ndarray, d_theta: np.ndarray,
           chi: np.ndarray, u: np.ndarray, s1: float, s2: float) -> None:
    """(39)-(41) with the derived sign and the robust signal c, paired with the regressors
    of the prediction that (s1, s2) measure: ξ and χ of two steps back, u of the last
    prediction."""
    sc = c[_SIGNAL]
    a1, a2 = s1 * sc, s2 * sc
    kp = c[_KAPPA]
    a1, a2 = a1 / (1.0 + kp * a1 * a1), a2 / (1.0 + kp * a2 * a2)
    a = st[_A_FG : _A_FG + 4]   # rows: F̂ joint 1, 2, Ĝ joint 1, 2 (Ĝ's stay 0 if γ_G = 0)
    a[0], a[1] = c[_GAMMA_F] * a1, c[_GAMMA_F] * a2
    gg = c[_GAMMA_G]
    if gg > 0.0:
        m = fg_theta.shape[1]
        x2 = rbf.norm2(xi, m, 2 * m)   # ‖ξ_G‖²
        u1, u2 = u[0], u[1]
        a[2] = gg * a1 * u1 / (1.0 + u1 * u1 * x2)
        a[3] = gg * a2 * u2 / (1.0 + u2 * u2 * x2)
    keep = c[_KEEP]
    rbf.update(fg_theta, xi, a, keep, c[_BOUND2_FG : _BOUND2_FG + 2])
    if c[_USE_DELTA] != 0.0:
        ad = st[_A_D : _A_D + 2]
        ad[0], ad[1] = c[_GAMMA_D] * a1, c[_GAMMA_D] * a2
        rbf.update(d_theta, chi, ad, keep, c[_BOUND2_D : _BOUND2_D + 1])


@kernel()
def _step(c: np.ndarray, model: np.ndarray, st: np.ndarray, k: int, q: np.ndarray, q_ref: np.ndarray,
          q_ref_next: np.ndarray, tau_last: np.ndarray, age: np.ndarray, out: np.ndarray,
          zeta_table: np.ndarray, fg_theta: np.ndarray, fg_y: np.ndarray, ring_xi: np.ndarray,
          ups_table: np.ndarray, d_theta: np.ndarray, d_y: np.ndarray, ring_chi: np.ndarray) -> None:
    """Cycle k of the law on the arrays of one DTSMNAC (model: controller/nominal.py's
    coefficients); out = [τ(k), S(k), internals].

    A joint whose sample is stale (age > 0) coasts: its q(k) is the model's prediction
    q̂(k|k−1), so the filter makes no correction and the weights learn nothing from it."""
    t0 = c[_T0]
    es = st[_EST : _EST + 4]
    fresh1, fresh2 = age[0] == 0, age[1] == 0
    q1 = q[0] if fresh1 else es[2]
    q2 = q[1] if fresh2 else es[3]
    r1, r2 = q_ref[0], q_ref[1]
    n1, n2 = q_ref_next[0], q_ref_next[1]
    u1, u2 = tau_last[0], tau_last[1]
    # Euler's q̈(k) is the mean acceleration of the two intervals around t_k (exact for a
    # zero-order hold): the torque of eq. (6) is the mean of τ(k−1) and τ(k−2).
    o = st[_TAU_PREV : _TAU_PREV + 2]
    m1, m2 = 0.5 * (u1 + o[0]), 0.5 * (u2 + o[1])
    o[0], o[1] = u1, u2
    sm, u = st[_SUM : _SUM + 2], st[_U : _U + 2]
    if k == 0:
        es[0] = es[2] = q1
        es[1] = es[3] = q2
    # (12)-(13): S(k) = e(k) + λ T0 Σ_{i<k} e(i)
    e1, e2 = q1 - r1, q2 - r2
    s1 = e1 + c[_LAM] * sm[0]
    s2 = e2 + c[_LAM + 1] * sm[1]
    # α-β filter of q(k), q(k−1) around the model's own prediction q̂(k|k−1)
    al, be = c[_ALPHA], c[_BETA]
    nu1, nu2 = q1 - es[2], q2 - es[3]
    depth = ring_xi.shape[0]
    slot = k % depth
    xi, chi = ring_xi[slot], ring_chi[slot]   # the regressors of the step two cycles back
    if c[_ADAPT] != 0.0 and k >= c[_DELAY]:
        ws, wc = c[_S_WEIGHT], c[_COMPOSITE]
        a1 = ws * s1 + wc * nu1 if fresh1 else 0.0
        a2 = ws * s2 + wc * nu2 if fresh2 else 0.0
        _adapt(c, st, xi, fg_theta, d_theta, chi, u, a1, a2)
    ec = c[_CLIP]
    so1, so2 = sm[0], sm[1]
    sm[0] += min(max(e1, -ec), ec) * t0
    sm[1] += min(max(e2, -ec), ec) * t0
    p1, p2 = es[0] + (al - be) * nu1, es[1] + (al - be) * nu2
    y1, y2 = es[2] + al * nu1, es[3] + al * nu2
    es[0], es[1] = y1, y2
    # prediction of q(k+1) with eq. (6), τ(k−1) and last cycle's net outputs
    f1, f2, g11, g12, g21, g22 = nominal.discrete_fg(model, y1, y2, p1, p2, t0)
    fn1, fn2, gn1, gn2 = fg_y[0], fg_y[1], fg_y[2], fg_y[3]
    dn1, dn2 = d_y[0], d_y[1]
    a1, a2 = fn1 + dn1, fn2 + dn2
    x1 = f1 + g11 * a1 + g12 * a2 + (1.0 + gn1) * (g11 * m1 + g12 * m2)
    x2 = f2 + g21 * a1 + g22 * a2 + (1.0 + gn2) * (g21 * m1 + g22 * m2)
    es[2], es[3] = x1, x2
    ia = c[_INV_ACCEL]
    u[0], u[1] = (g11 * m1 + g12 * m2) * ia, (g21 * m1 + g22 * m2) * ia
    # the step-ahead quantities: ê(k+1), Ŝ(k+1), q_ref(k+2)
    w1, w2 = 2.0 * n1 - r1, 2.0 * n2 - r2
    he1, he2 = x1 - n1, x2 - n2
    hs1 = he1 + c[_LAM] * sm[0]
    hs2 = he2 + c[_LAM + 1] * sm[1]
    # ζ(k): the reference state τ(k) is for (or the predicted state q̂(k+1), (q̂(k+1) − q(k))/T0
    # the law evaluates F̂ at); ξ_F, ξ_G (kept in the ring for the update S(k + pairing_delay)
    # will make) and this step's net outputs
    qc1, qc2 = c[_QC], c[_QC + 1]
    iv = c[_INV_VEL]
    zeta = st[_ZETA : _ZETA + 4]
    if c[_STATE_ZETA] != 0.0:
        zeta[0], zeta[1], zeta[2], zeta[3] = x1 - qc1, x2 - qc2, (x1 - y1) * iv, (x2 - y2) * iv
    else:
        zeta[0], zeta[1], zeta[2], zeta[3] = w1 - qc1, w2 - qc2, (w1 - n1) * iv, (w2 - n2) * iv
    rbf.activate(zeta_table, zeta, xi)
    rbf.output(fg_theta, xi, fg_y)
    fn1, fn2, gn1, gn2 = fg_y[0], fg_y[1], fg_y[2], fg_y[3]
    if c[_USE_DELTA] != 0.0:
        fill_upsilon(c, st, hs1, hs2, s1, s2, u1, u2, w1 - qc1, w2 - qc2)
        rbf.activate(ups_table, st[_UPS : _UPS + _ups_size(int(c[_HISTORY]))], chi)
        rbf.output(d_theta, chi, d_y)
        dn1, dn2 = d_y[0], d_y[1]
    # F̂(k+1), Ĝ(k+1), δ̂(k+1) on the nominal prior
    F1, F2, G11, G12, G21, G22 = nominal.discrete_fg(model, x1, x2, y1, y2, t0)
    c1, c2 = G11 * fn1 + G12 * fn2, G21 * fn1 + G22 * fn2
    d1, d2 = G11 * dn1 + G12 * dn2, G21 * dn1 + G22 * dn2
    # (25) at k+1
    rob1 = c[_ROB] * _sat(hs1 / c[_PHI])
    rob2 = c[_ROB + 1] * _sat(hs2 / c[_PHI + 1])
    # the reaching law's memory: μ ΔŜ(k+1), ΔŜ(k+1) = Ŝ(k+1) − S(k) on the filtered q(k)
    mu1 = c[_MU] * (hs1 - (y1 - r1) - c[_LAM] * so1)
    mu2 = c[_MU + 1] * (hs2 - (y2 - r2) - c[_LAM + 1] * so2)
    v1 = (-(F1 + c1) - d1 + w1 - c[_RHO] * he1 - c[_KDT] * hs1 - rob1 + mu1) / (1.0 + gn1)
    v2 = (-(F2 + c2) - d2 + w2 - c[_RHO + 1] * he2 - c[_KDT + 1] * hs2 - rob2 + mu2) / (1.0 + gn2)
    mm11, mm12, mm21, mm22 = nominal.mass_matrix(model, x2)
    it = c[_INV_T0_2]
    lim1, lim2 = c[_LIM], c[_LIM + 1]
    out[0] = min(max((mm11 * v1 + mm12 * v2) * it, -lim1), lim1)
    out[1] = min(max((mm21 * v1 + mm22 * v2) * it, -lim2), lim2)
    # the surface history S(k−1)… for υ, newest first
    n = int(c[_HISTORY])
    sh = st[_UPS + _ups_size(n) :]
    for j in range(n - 1, 0, -1):
        sh[2 * j], sh[2 * j + 1] = sh[2 * j - 2], sh[2 * j - 1]
    sh[0], sh[1] = s1, s2
    out[2], out[3] = s1, s2
    out[4], out[5] = F1 + c1, F2 + c2
    out[6], out[7] = (1.0 + gn1) * G11 * 1e6, (1.0 + gn1) * G12 * 1e6
    out[8], out[9] = (1.0 + gn2) * G21 * 1e6, (1.0 + gn2) * G22 * 1e6
    out[10], out[11] = d1 * 1e6, d2 * 1e6


@kernel("void(f8[::1], i8, f8[:], f8[:], f8[:], f8[:], i8[::1])")
def _cycle(arena: np.ndarray, k: int, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
           tau_last: np.ndarray, age: np.ndarray) -> None:
    """DTSMNAC.step over its arena: the governed reference (controller/governor.py), then
    cycle k of the law (`_step`), in one compiled call of six arrays."""
    r, rn = governed(part(arena, _P_GOVERNOR), q, q_ref, q_ref_next, age)
    _step(part(arena, _P_C), part(arena, _P_MODEL), part(arena, _P_ST), k, q, r, rn, tau_last, age,
          part(arena, _P_OUT), part2(arena, _P_ZETA_TABLE), part2(arena, _P_FG_THETA),
          part(arena, _P_FG_Y), part2(arena, _P_RING_XI), part2(arena, _P_UPS_TABLE),
          part2(arena, _P_D_THETA), part(arena, _P_D_Y), part2(arena, _P_RING_CHI))
