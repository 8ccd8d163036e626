"""The cross test's reference: a quiet-head filter on one camera's depths alone."""

from __future__ import annotations

__all__ = ["QuietTrack"]

#: the rate variance a reference starts with, (mm/s)²: a head at rest moves ≪ 10 mm/s
_V0 = 100.0


class QuietTrack:
    """A quiet-head filter on one camera's depths: constant velocity, continuous white-noise
    acceleration of density ``q`` (mm²/s³), state ``[d mm, ḋ mm/s]``. Plain floats (one
    update per camera frame; the bench runs hours of them)::

        x⁻ = F x,  P⁻ = F P Fᵀ + q [[Δt³/3, Δt²/2], [Δt²/2, Δt]],  F = [[1, Δt], [0, 1]]
        K = P⁻ Hᵀ / (P⁻_dd + R),  x = x⁻ + K (z − d⁻),  P = (I − K H) P⁻
    """

    __slots__ = ("t", "d", "v", "pdd", "pdv", "pvv")

    def __init__(self, t: float, z: float, R: float) -> None:
        self.t = float(t)
        self.d, self.v = float(z), 0.0
        self.pdd, self.pdv, self.pvv = float(R), 0.0, _V0

    def predict(self, t: float, q: float) -> tuple[float, float, float, float, float]:
        """``(d, ḋ, P_dd, P_dḋ, P_ḋḋ)`` at ``t`` (no earlier than the last update)."""
        dt = max(0.0, t - self.t)
        dt2 = dt * dt
        return (
            self.d + dt * self.v,
            self.v,
            self.pdd + 2.0 * dt * self.pdv + dt2 * self.pvv + q * dt2 * dt / 3.0,
            self.pdv + dt * self.pvv + q * dt2 / 2.0,
            self.pvv + q * dt,
        )

    def update(self, t: float, z: float, R: float, q: float) -> None:
        """Fold in depth ``z`` (mm, variance ``R`` mm²) captured at ``t``."""
        d, v, a, b, c = self.predict(t, q)
        S = a + R
        kd, kv = a / S, b / S
        nu = z - d
        self.d, self.v = d + kd * nu, v + kv * nu
        self.pdd, self.pdv, self.pvv = a - kd * a, b - kd * b, c - kv * b
        self.t = max(self.t, t)
