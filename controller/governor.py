"""The recovery governor: the reference a high-gain law is given after a jolt it cannot take in one step.

A payload picked up on the move, a collision, a jolt: the error jumps by a millimetre-radian
in a few milliseconds. DTSMNAC's one-step law answers any error by asking for the torque that
removes it within a few periods; past a few tenths of a mrad (joint 2, at the default slew limit)
what it asks cannot be delivered, the slew-limited torque lags its wish, overshoots, and the loop
grows into a limit cycle at the clamp (docs/controller.md, "Large signals"). The governor keeps the law
where its demands are deliverable, a reference governor in the sense of constrained control:
the law tracks a governed reference r + d, not r.

Per joint, the offset d decays to 0 as a critically damped pair at ω (`hz`), exactly
discretised,

    [d, ḋ](k+1) = e^{−ωT0} [[1 + ωT0, T0], [−ω²T0, 1 − ωT0]] [d, ḋ](k),

and whenever the error relative to it, e − d with e = q − r, would leave ±`band`, d is moved to
keep it on the band's edge, its speed left as it was: the governed reference keeps converging
at its own pace and does not take the arm's jolted speed (taking a share of it was measured
worse, docs/controller.md). |d| never exceeds `limit`: the governor
is for the jolts a working arm meets, not for hiding a stalled one, whose law must still reach
the clamp and trip `torque_saturated`. Inside the band nothing changes: while |e| stays below
the band from the start, d is exactly 0 and the law's inputs are r itself, bit for bit. A stale
sample (age > 0) moves nothing: the offset keeps decaying.
"""

from __future__ import annotations

import math

import numpy as np

from configs.schema import ComputedTorqueConfig, DtsmnacConfig, PidConfig
from numeric.jit import kernel

# Layout of the constants (RecoveryGovernor._c): band and limit per joint, the transition
# matrix, whether it is on.
_BAND, _LIMIT, _A00, _A01, _A10, _A11, _ON, _N_CONST = 0, 2, 4, 5, 6, 7, 8, 9
# Layout of its one buffer (RecoveryGovernor.buffer): the constants, the state (d1, d2, ḋ1, ḋ2,
# the count of cycles it moved d), the governed q_ref and q_ref_next.
_C, _ST, _OUT, _NEXT, SIZE = 0, _N_CONST, _N_CONST + 5, _N_CONST + 7, _N_CONST + 9


class RecoveryGovernor:
    """The governed reference q_ref + d(k), q_ref_next + d(k+1), into preallocated arrays."""

    def __init__(self, band_rad: tuple[float, float], limit_rad: tuple[float, float], hz: float,
                 period_s: float, buffer: np.ndarray | None = None) -> None:
        """`buffer`: SIZE float64s its arrays are views of (a part of a controller's arena,
        whose compiled step governs through it: `governed`); a new one if None."""
        self.buffer = np.zeros(SIZE) if buffer is None else buffer
        self._c = c = self.buffer[_C : _C + _N_CONST]
        c[_BAND], c[_BAND + 1] = band_rad
        c[_LIMIT], c[_LIMIT + 1] = limit_rad
        w = 2.0 * math.pi * hz
        x = math.exp(-w * period_s)
        c[_A00], c[_A01] = x * (1.0 + w * period_s), x * period_s
        c[_A10], c[_A11] = -x * w * w * period_s, x * (1.0 - w * period_s)
        self.enabled = math.isfinite(band_rad[0]) or math.isfinite(band_rad[1])
        c[_ON] = 1.0 if self.enabled else 0.0
        self._st = self.buffer[_ST:_OUT]   # d1, d2, ḋ1, ḋ2, the count of cycles it moved d
        self._st[:] = 0.0
        self.offset = self._st[:2]
        self.q_ref = self.buffer[_OUT:_NEXT]
        self.q_ref_next = self.buffer[_NEXT:SIZE]

    @classmethod
    def of(cls, params: PidConfig | ComputedTorqueConfig | DtsmnacConfig, period_s: float,
           buffer: np.ndarray | None = None) -> RecoveryGovernor:
        """The governor a controller's section configures (its recovery_* keys)."""
        return cls(params.recovery_band, params.recovery_limit, params.recovery_hz, period_s, buffer)

    def reset(self) -> None:
        self._st[:] = 0.0

    @property
    def interventions(self) -> int:
        """Joint-cycles in which the error left the band and the governor moved the reference."""
        return int(self._st[4])

    def references(self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
                   age: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This cycle's (q_ref, q_ref_next) for the law: the governed ones, or the given ones
        untouched when the governor is off."""
        if not self.enabled:
            return q_ref, q_ref_next
        _govern(self.buffer, q, q_ref, q_ref_next, age)
        return self.q_ref, self.q_ref_next


@kernel()
def governed(g: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
             age: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a controller's compiled step: the law's (q_ref, q_ref_next) in the governor's buffer
    `g`, governed, or exact copies of the given ones when it is off."""
    out, out_next = g[_OUT:_NEXT], g[_NEXT:SIZE]
    if g[_C + _ON] != 0.0:
        govern(g[_C:_ST], g[_ST:_OUT], q, q_ref, q_ref_next, age, out, out_next)
    else:
        out[0], out[1] = q_ref[0], q_ref[1]
        out_next[0], out_next[1] = q_ref_next[0], q_ref_next[1]
    return out, out_next


@kernel()
def govern(c: np.ndarray, st: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
           age: np.ndarray, out: np.ndarray, out_next: np.ndarray) -> None:
    """One cycle of RecoveryGovernor over its constants `c` and state `st`."""
    a00, a01, a10, a11 = c[_A00], c[_A01], c[_A10], c[_A11]
    for j in range(2):
        d0, v0 = st[j], st[2 + j]
        d = a00 * d0 + a01 * v0
        v = a10 * d0 + a11 * v0
        if age[j] == 0:
            e = q[j] - q_ref[j]
            band = c[_BAND + j]
            edge = e - band if d < e - band else (e + band if d > e + band else d)
            lim = c[_LIMIT + j]
            edge = -lim if edge < -lim else (lim if edge > lim else edge)
            if edge != d:
                d = edge
                st[4] += 1.0
        st[j], st[2 + j] = d, v
        out[j] = q_ref[j] + d
        out_next[j] = q_ref_next[j] + (a00 * d + a01 * v)


@kernel("void(f8[::1], f8[:], f8[:], f8[:], i8[::1])")
def _govern(g: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, age: np.ndarray) -> None:
    """RecoveryGovernor.references over its buffer `g` (one array: each array a compiled call
    takes costs its unboxing)."""
    govern(g[_C:_ST], g[_ST:_OUT], q, q_ref, q_ref_next, age, g[_OUT:_NEXT], g[_NEXT:SIZE])
