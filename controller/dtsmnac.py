"""DTSMNAC: discrete-time sliding-mode neuro-adaptive control, paper §3-5 with DESIGN.md §5.

Per cycle k (q(k) measured, τ(k−1) = the torque sent last cycle):
  e(k) = q(k) − q_ref(k),  S(k) = e(k) + λ T0 Σ_{i<k} e(i)                        (12)-(13)
  ρ = diag(λ T0 − 1)                                                                (14)
  τ = Ĝ⁻¹ [−F̂ − δ̂ + q_ref⁺ − ρ e − K_d T0 S − η T0 sat(S/φ) + τ_Δ],  τ_Δ = −Δ sat(S/φ)  (25)

Choices where the paper is silent, ambiguous or wrong (see docs/controller.md):
- Dead time. On the CiA 402 bus τ(k) acts over [t_{k+1}, t_{k+2}], not [t_k, t_{k+1}] as
  eq. (6) assumes. The law is therefore applied one step ahead: q(k+1) is predicted with
  the model of eq. (6) and the torque τ(k−1) already on its way,
      q̂(k+1) = F̂(k) + Ĝ(k) τ(k−1) + δ̂(k),
  and (25) is evaluated at k+1 with q̂(k+1), q(k), q_ref(k+2) (extrapolated linearly from
  q_ref(k), q_ref(k+1): an error of T0² q̈_ref ≈ 1e-7 rad, far below one encoder count).
  The nets are evaluated once per cycle, at the step-ahead regressor, and those outputs
  are reused next cycle for the prediction (they describe exactly that transition).
- Nominal prior and units. F̂ = F_nom + G_nom f_NN, δ̂ = G_nom d_NN (f_NN, d_NN in N·m),
  Ĝ = diag(1 + g_NN) G_nom (g_NN dimensionless): the nets learn torque-like corrections
  of order 1 instead of G ≈ 1e-6 directly. F_nom, G_nom are eqs. (4)-(8) of the printed
  eq. (2) (controller/nominal.py).
- Regressors. ζ = [q(k)…q(k−n), τ, q_ref⁺] is fed in well-conditioned coordinates, an
  invertible linear map of the same samples: q(k) and the n backward-difference
  velocities, each scaled to O(1) (positions about the mid pose, / 1 rad; velocities
  / velocity_scale; torque / torque_scale). Raw q(k), q(k−1) differ by 1e-4 rad and a
  Gaussian of them could not see velocity, which the friction mismatch depends on.
  υ = [S(k)…S(k−n), τ, q_ref⁺] likewise, S / s_scale. τ in the regressors is τ(k−1),
  the latest torque known.
- Adaptation (39)-(41) are written for θ̃ = θ* − θ̂. From (38), ΔS = θ̃ᵀξ + …, so the
  estimate moves the other way: θ̂_F,i += γ_F (S_i/s_scale) ξ, θ̂_G,i += γ_G (S_i/s_scale)
  ξ_G u_i, θ̂_δ,i += γ_δ (S_i/s_scale) χ, with u = M̂⁻¹τ / accel_scale (the τ_i of (40)
  in the units of Ĝ's correction).
- Pairing. S(k) measures the torque computed two cycles earlier (one period dead time
  plus the step ahead), so it updates the weights with the regressor of THAT step
  (a ring of `pairing_delay` = 2 regressors), not the current one.
- Projection onto Ω_θ: after each update every row is projected onto ‖θ_i‖₂ ≤ bound.
  For Ĝ the radius is bound_g/√m: with 0 < ξ_j ≤ 1, |g_i| ≤ ‖θ_G,i‖₂ ‖ξ‖₂ ≤ bound_g < 1,
  so Ĝ = diag(1 + g) G_nom stays invertible (det M̂ ≥ 1.40) whatever the input.
- Zero-order hold. Euler's q̈(k) is, for torque held over each period, exactly the mean
  acceleration of the two periods around t_k, so the torque of eq. (6) is the mean of the
  two torques acting there; the prediction uses (τ(k−1) + τ(k−2))/2. The law's output is
  sent as is: inverting the mean exactly (τ = 2τ̄ − τ(k−1)) has an undamped mode at z = −1.
- Encoder quantisation. The one-step law reacts to q(k) − q(k−1) with gain M/T0²: one
  count (1.5e-5 rad) would be 30 N·m, beyond the slew limit. q(k), q(k−1) in F, the
  prediction and ζ are therefore those of a critically damped α-β filter around the
  model's own prediction q̂(k|k−1) (bandwidth observer_hz, α = 1 − θ², β = (1 − θ)²,
  θ = exp(−2π f T0)); S, and hence the integral action and the adaptation, use the
  measured q.
- Separate centres c_G for Ĝ (eq. (27) prints c_F). Centres default to a seeded uniform
  draw in [−1, 1]^d (the paper starts from random values), widths σ per net.
- (58) is garbled: τ_Δ = −Δ sat(S/φ), and the η T0 sign(S) of the reaching law is also
  smoothed with the same boundary layer φ (the paper's "chattering" remark).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller import nominal
from controller.base import Controller
from controller.kinematics import inverse
from controller.rbf import RBFLayer, project_rows

DEFAULTS: dict[str, Any] = {
    "lambda": [40.0, 40.0],          # 1/s: e decays like (1 − λT0)^k on the surface
    "kd": [150.0, 150.0],             # 1/s: reaching law, S(k+1) − S(k) = −K_d T0 S(k) − …
    "eta": [0.0, 0.0],               # rad/s: η T0 sat(S/φ) of the reaching law
    "delta": [0.0, 0.0],             # rad: robust term τ_Δ = −Δ sat(S/φ)
    "phi": [1e-4, 1e-4],             # rad: boundary layer of sat(S/φ)
    "neurons": 5,                    # m, per net (paper: 5)
    "history": 1,                    # n: q(k)…q(k−n), S(k)…S(k−n) in the regressors
    "sigma_f": 2.0,                  # widths of the F̂, Ĝ, δ̂ Gaussians (regressor units)
    "sigma_g": 2.0,
    "sigma_delta": 2.0,
    "centres_f": None,               # m × d lists; null = seeded uniform draw in [−1, 1]^d
    "centres_g": None,
    "centres_delta": None,
    "seed": 1,
    "gamma_f": 3e-4,                 # N·m per unit of S/s_scale per cycle
    "gamma_g": 0.0,                  # 1 per unit of (S/s_scale)·(u/accel_scale) per cycle
    "gamma_delta": 0.0,             # N·m per unit of S/s_scale per cycle
    "bound_f": 10.0,                 # ‖θ_F,i‖₂ ≤ bound_f (N·m)
    "bound_g": 0.5,                  # |g_i| ≤ bound_g < 1 (ball radius bound_g/√m)
    "bound_delta": 10.0,             # ‖θ_δ,i‖₂ ≤ bound_delta (N·m)
    "s_scale": 1e-5,                 # rad: S in the regressor and the update laws
    "velocity_scale": 0.5,           # rad/s
    "torque_scale": 20.0,            # N·m
    "accel_scale": 10.0,             # rad/s²
    "pairing_delay": 2,              # cycles from a regressor to the S that measures it (0, 1: latest)
    "observer_hz": 40.0,             # bandwidth of the α-β state filter on the encoder
    "adapt": True,                   # false = frozen weights (the nominal-model law)
}


def dtsmnac_params(user: dict | None) -> dict[str, Any]:
    """DEFAULTS with the user's controller.dtsmnac mapping merged over them (validated)."""
    params = {k: (list(v) if isinstance(v, list) else v) for k, v in DEFAULTS.items()}
    for key, value in (user or {}).items():
        if key not in DEFAULTS:
            raise ValueError(f"controller.dtsmnac.{key}: unknown key (known: {', '.join(DEFAULTS)})")
        params[key] = value
    for key in ("lambda", "kd", "eta", "delta", "phi"):
        v = params[key]
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
            raise ValueError(f"controller.dtsmnac.{key}: must be two numbers")
        params[key] = [float(x) for x in v]
        if min(params[key]) < 0.0 or (key == "phi" and min(params[key]) <= 0.0):
            raise ValueError(f"controller.dtsmnac.{key}: must be >= 0 (phi > 0)")
    for key in ("neurons", "history", "seed", "pairing_delay"):
        if not isinstance(params[key], int) or isinstance(params[key], bool) or params[key] < 0:
            raise ValueError(f"controller.dtsmnac.{key}: must be an integer >= 0")
    if params["neurons"] < 1 or params["history"] < 1:
        raise ValueError("controller.dtsmnac.neurons and .history must be >= 1")
    if not isinstance(params["adapt"], bool):
        raise ValueError("controller.dtsmnac.adapt: must be true or false")
    for key in ("sigma_f", "sigma_g", "sigma_delta", "s_scale", "velocity_scale", "torque_scale",
                "accel_scale", "bound_f", "bound_delta"):
        if not isinstance(params[key], (int, float)) or params[key] <= 0:
            raise ValueError(f"controller.dtsmnac.{key}: must be a number > 0")
        params[key] = float(params[key])
    for key in ("gamma_f", "gamma_g", "gamma_delta"):
        if not isinstance(params[key], (int, float)) or params[key] < 0:
            raise ValueError(f"controller.dtsmnac.{key}: must be a number >= 0")
        params[key] = float(params[key])
    if not 0.0 < float(params["bound_g"]) < 1.0:
        raise ValueError("controller.dtsmnac.bound_g: must be in (0, 1) so Ĝ stays invertible")
    params["bound_g"] = float(params["bound_g"])
    return params


def _centres(given: Any, m: int, d: int, rng: np.random.Generator, key: str) -> np.ndarray:
    drawn = rng.uniform(-1.0, 1.0, size=(m, d))  # always drawn: the seed's stream is stable
    if given is None:
        return drawn
    c = np.asarray(given, dtype=float)
    if c.shape != (m, d):
        raise ValueError(f"controller.dtsmnac.{key}: must be {m} × {d} (neurons × regressor size)")
    return c


class DTSMNAC(Controller):
    """The paper's controller with the nominal model as prior and one-step-ahead law."""

    name = "dtsmnac"

    def __init__(self, config: dict) -> None:
        super().__init__()
        p = dtsmnac_params(config["controller"].get("dtsmnac"))
        self.params = p
        self.t0 = t0 = float(config["loop"]["period_s"])
        self.limit = [float(v) for v in config["safety"]["torque_limit_nm"]]
        self.lam = p["lambda"]
        self.kd, self.eta, self.delta, self.phi = p["kd"], p["eta"], p["delta"], p["phi"]
        self.rho = [lam * t0 - 1.0 for lam in self.lam]
        self.adapt = p["adapt"]
        self.update_sign = 1.0   # +1: θ̂ moves opposite to (39)-(41)'s θ̃ (derived from (38))
        m, n = p["neurons"], p["history"]
        self.m, self.n = m, n
        rb = config["robot"]
        cx, cy = (float(v) for v in config["trajectory"]["centre_m"])
        self._qc = inverse(cx, cy, float(rb["l1_m"]), float(rb["l2_m"]), int(rb["elbow"]))
        d = 2 * (n + 1) + 4
        rng = np.random.default_rng(p["seed"])
        cf = _centres(p["centres_f"], m, d, rng, "centres_f")
        cg = _centres(p["centres_g"], m, d, rng, "centres_g")
        cd = _centres(p["centres_delta"], m, d, rng, "centres_delta")
        widths = np.r_[np.full(m, p["sigma_f"]), np.full(m, p["sigma_g"])]
        self._zeta_net = RBFLayer(np.vstack([cf, cg]), widths)
        self._ups_net = RBFLayer(cd, np.full(m, p["sigma_delta"]))
        self.theta_f = np.zeros((2, m))
        self.theta_g = np.zeros((2, m))
        self.theta_d = np.zeros((2, m))
        self._weights = np.zeros(6 * m)
        self.zeta = np.zeros(d)
        self.upsilon = np.zeros(d)
        depth = max(p["pairing_delay"], 1)
        self._ring_xi = np.zeros((depth, 2 * m))   # [ξ_F, ξ_G] of past steps
        self._ring_chi = np.zeros((depth, m))
        self._ring_u = np.zeros((depth, 2))        # u = M̂⁻¹τ / accel_scale of past steps
        self._g_ball = p["bound_g"] / math.sqrt(m)
        if not isinstance(p["observer_hz"], (int, float)) or p["observer_hz"] <= 0:
            raise ValueError("controller.dtsmnac.observer_hz: must be a number > 0")
        th = math.exp(-2.0 * math.pi * float(p["observer_hz"]) * t0)
        self._alpha, self._beta = 1.0 - th * th, (1.0 - th) ** 2
        self.reset(np.zeros(2))

    # -- state ------------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> None:
        self.theta_f[:] = 0.0
        self.theta_g[:] = 0.0
        self.theta_d[:] = 0.0
        self._ring_xi[:] = 0.0
        self._ring_chi[:] = 0.0
        self._ring_u[:] = 0.0
        self._k = 0
        q1, q2 = float(q0[0]), float(q0[1])
        self._qh = [[q1, q2] for _ in range(self.n + 1)]   # q(k−1), q(k−2), … (newest first)
        self._sh = [[0.0, 0.0] for _ in range(self.n + 1)]  # S(k−1), …
        self._sum = [0.0, 0.0]                              # Σ_{i<k} e(i) T0
        self._f_nn = [0.0, 0.0]                             # last cycle's net outputs (N·m, 1)
        self._g_nn = [0.0, 0.0]
        self._d_nn = [0.0, 0.0]
        self._tau_prev = [0.0, 0.0]                         # τ(k−2)
        self._est = [q1, q2, q1, q2]                        # q̃(k−1), q̂(k|k−1)
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def weights(self) -> np.ndarray:
        m = self.m
        w = self._weights
        w[: 2 * m] = self.theta_f.ravel()
        w[2 * m : 4 * m] = self.theta_g.ravel()
        w[4 * m :] = self.theta_d.ravel()
        return w

    # -- one cycle --------------------------------------------------------------------
    def _adapt(self, s1: float, s2: float) -> None:
        """(39)-(41) with the derived sign, S(k) paired with the regressor that produced it."""
        p, m = self.params, self.m
        slot = self._k % self._ring_xi.shape[0]
        xi, chi, u = self._ring_xi[slot], self._ring_chi[slot], self._ring_u[slot]
        sc = self.update_sign / p["s_scale"]
        for i, s in ((0, s1), (1, s2)):
            a = s * sc
            self.theta_f[i] += (p["gamma_f"] * a) * xi[:m]
            self.theta_g[i] += (p["gamma_g"] * a * float(u[i])) * xi[m:]
            self.theta_d[i] += (p["gamma_delta"] * a) * chi
        project_rows(self.theta_f, p["bound_f"])
        project_rows(self.theta_g, self._g_ball)
        project_rows(self.theta_d, p["bound_delta"])

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray
    ) -> np.ndarray:
        p, t0, n, m = self.params, self.t0, self.n, self.m
        q1, q2 = float(q[0]), float(q[1])
        r1, r2 = float(q_ref[0]), float(q_ref[1])
        n1, n2 = float(q_ref_next[0]), float(q_ref_next[1])
        u1, u2 = float(tau_last[0]), float(tau_last[1])
        # Euler's q̈(k) is the mean acceleration of the two intervals around t_k (exact for a
        # zero-order hold): the torque of eq. (6) is the mean of τ(k−1) and τ(k−2).
        o = self._tau_prev
        m1, m2 = 0.5 * (u1 + o[0]), 0.5 * (u2 + o[1])
        o[0], o[1] = u1, u2
        qh, sh, sm = self._qh, self._sh, self._sum
        if self._k == 0:
            for h in qh:
                h[0], h[1] = q1, q2
            es = self._est
            es[0] = es[2] = q1
            es[1] = es[3] = q2
        # (12)-(13): S(k) = e(k) + λ T0 Σ_{i<k} e(i)
        e1, e2 = q1 - r1, q2 - r2
        s1 = e1 + self.lam[0] * sm[0]
        s2 = e2 + self.lam[1] * sm[1]
        if self.adapt and self._k >= p["pairing_delay"]:
            self._adapt(s1, s2)
        sm[0] += e1 * t0
        sm[1] += e2 * t0
        # α-β filter: the encoder's count steps would reach τ with gain M/T0² (30 N·m per
        # count); filter q(k), q(k−1) against the model's own prediction q̂(k|k−1)
        es, al, be = self._est, self._alpha, self._beta
        nu1, nu2 = q1 - es[2], q2 - es[3]
        p1, p2 = es[0] + (al - be) * nu1, es[1] + (al - be) * nu2
        y1, y2 = es[2] + al * nu1, es[3] + al * nu2
        es[0], es[1] = y1, y2
        # prediction of q(k+1) with eq. (6) and τ(k−1), the torque acting over [t_k, t_k+1]
        f1, f2, g11, g12, g21, g22 = nominal.discrete_fg(y1, y2, p1, p2, t0)
        fn, gn, dn = self._f_nn, self._g_nn, self._d_nn
        a1 = fn[0] + dn[0]
        a2 = fn[1] + dn[1]
        b1 = (1.0 + gn[0]) * (g11 * m1 + g12 * m2)
        b2 = (1.0 + gn[1]) * (g21 * m1 + g22 * m2)
        x1 = f1 + g11 * a1 + g12 * a2 + b1
        x2 = f2 + g21 * a1 + g22 * a2 + b2
        es[2], es[3] = x1, x2
        q1, q2 = y1, y2
        # the step-ahead quantities: ê(k+1), Ŝ(k+1), q_ref(k+2)
        w1, w2 = 2.0 * n1 - r1, 2.0 * n2 - r2
        he1, he2 = x1 - n1, x2 - n2
        hs1 = he1 + self.lam[0] * sm[0]
        hs2 = he2 + self.lam[1] * sm[1]
        # regressors ζ̂(k+1), υ̂(k+1)
        z, y = self.zeta, self.upsilon
        qc1, qc2 = self._qc
        vs, ts, ss = p["velocity_scale"], p["torque_scale"], p["s_scale"]
        z[0], z[1] = x1 - qc1, x2 - qc2
        z[2], z[3] = (x1 - q1) / (t0 * vs), (x2 - q2) / (t0 * vs)
        y[0], y[1] = hs1 / ss, hs2 / ss
        y[2], y[3] = s1 / ss, s2 / ss
        prev1, prev2 = q1, q2
        for j in range(1, n):
            o1, o2 = qh[j - 1]
            z[2 + 2 * j], z[3 + 2 * j] = (prev1 - o1) / (t0 * vs), (prev2 - o2) / (t0 * vs)
            prev1, prev2 = o1, o2
            y[2 + 2 * j], y[3 + 2 * j] = sh[j - 1][0] / ss, sh[j - 1][1] / ss
        base = 2 * (n + 1)
        z[base], z[base + 1] = u1 / ts, u2 / ts
        z[base + 2], z[base + 3] = w1 - qc1, w2 - qc2
        y[base:] = z[base:]
        xi = self._zeta_net.activate(z)
        chi = self._ups_net.activate(y)
        fn[0], fn[1] = float(self.theta_f[0] @ xi[:m]), float(self.theta_f[1] @ xi[:m])
        gn[0], gn[1] = float(self.theta_g[0] @ xi[m:]), float(self.theta_g[1] @ xi[m:])
        dn[0], dn[1] = float(self.theta_d[0] @ chi), float(self.theta_d[1] @ chi)
        # F̂(k+1), Ĝ(k+1), δ̂(k+1) on the nominal prior
        F1, F2, G11, G12, G21, G22 = nominal.discrete_fg(x1, x2, q1, q2, t0)
        a1, a2 = fn[0] + dn[0], fn[1] + dn[1]
        c1 = G11 * fn[0] + G12 * fn[1]
        c2 = G21 * fn[0] + G22 * fn[1]
        d1 = G11 * dn[0] + G12 * dn[1]
        d2 = G21 * dn[0] + G22 * dn[1]
        # (25) at k+1
        rob1 = (self.eta[0] * t0 + self.delta[0]) * _sat(hs1 / self.phi[0])
        rob2 = (self.eta[1] * t0 + self.delta[1]) * _sat(hs2 / self.phi[1])
        v1 = -(F1 + c1) - d1 + w1 - self.rho[0] * he1 - self.kd[0] * t0 * hs1 - rob1
        v2 = -(F2 + c2) - d2 + w2 - self.rho[1] * he2 - self.kd[1] * t0 * hs2 - rob2
        v1 /= 1.0 + gn[0]
        v2 /= 1.0 + gn[1]
        m11, m12, m21, m22 = nominal.mass_matrix(x2)
        it = 1.0 / (t0 * t0)
        out = self.tau
        tau1 = (m11 * v1 + m12 * v2) * it
        tau2 = (m21 * v1 + m22 * v2) * it
        lim1, lim2 = self.limit
        out[0] = min(max(tau1, -lim1), lim1)
        out[1] = min(max(tau2, -lim2), lim2)
        # remember this step's regressor for the update that S(k + pairing_delay) will make
        slot = self._k % self._ring_xi.shape[0]
        self._ring_xi[slot] = xi
        self._ring_chi[slot] = chi
        as_ = p["accel_scale"]
        self._ring_u[slot, 0] = (G11 * out[0] + G12 * out[1]) * it / as_
        self._ring_u[slot, 1] = (G21 * out[0] + G22 * out[1]) * it / as_
        # histories
        for j in range(n, 0, -1):
            qh[j][0], qh[j][1] = qh[j - 1]
            sh[j][0], sh[j][1] = sh[j - 1]
        qh[0][0], qh[0][1] = q1, q2
        sh[0][0], sh[0][1] = s1, s2
        self.s[0], self.s[1] = s1, s2
        ii = self.internals
        ii[0], ii[1] = F1 + c1, F2 + c2
        ii[2], ii[3] = (1.0 + gn[0]) * G11 * 1e6, (1.0 + gn[0]) * G12 * 1e6
        ii[4], ii[5] = (1.0 + gn[1]) * G21 * 1e6, (1.0 + gn[1]) * G22 * 1e6
        ii[6], ii[7] = d1 * 1e6, d2 * 1e6
        self._k += 1
        return out


def _sat(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
