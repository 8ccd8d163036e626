"""Each camera's real measurement noise, estimated in central from its tracker's innovations.

The trackers keep their published ``R`` (``tracker.sensors.<name>.R_mm2``), but the cameras'
static-target noise (DESIGN.md, the simulator's ``sim`` section) is several times smaller: the
declared covariances are too large. Every
track frame carries the raw depth ``z``, the gain ``K`` and the posterior ``x``, so central
can rebuild each local filter's innovation from two consecutive frames (same ``src``,
``seq`` + 1) and match its variance (covariance matching, Mehra 1972 / Myers & Tapley 1976)::

    ν_k  = z_k − H F(Δt) x_{k−1}                   the tracker's own innovation (mm)
    E ν² = H Π⁻_k Hᵀ + R                           R: the camera's real noise variance

``Π`` is the local filter's *actual* error covariance, carried with the tracker's gains and
the estimated ``R̂`` (the filter's own ``P`` assumes the declared ``R``), under central's
quiet motion model (continuous white-noise acceleration of density ``q``,
:func:`cwna_noise`)::

    Π⁻ = F Π Fᵀ + Q_c(Δt),    Π = (I − K H) Π⁻ (I − K H)ᵀ + K R̂ Kᵀ

and, with exponential forgetting of time constant ``window_s`` (weights ``λ = e^{−Δt/τ}``),

.. math::

    \\hat R = \\frac{\\sum_k w_k (ν_k^2 − H Π^-_k H^T)}{\\sum_k w_k}

Because the trackers are fast (σ_a² = 2000), ``H Π⁻ Hᵀ`` is a small part of ``R``: the estimate
hardly depends on the motion model, and a moving head (tracked by the fast filters) barely
enters ``ν``. The declared ``R`` enters as a prior of ``prior_samples`` pseudo-innovations
that is forgotten like the data (``R̂`` starts at the declared value and moves smoothly to
the camera's: an abrupt switch would make the fused estimate jump); the first ``settle``
innovations of each chain (the tracker's start-up, whose ``P₀`` dominates
``Π``) are skipped. A frame
whose measurement the tracker rejected (``z`` with ``K`` None) is not an innovation sample;
``ν²`` is clipped at ``clip · E ν²`` so that a detection glitch cannot blow ``R̂`` up. A
tracker restart (``src`` changes, ``seq`` not consecutive) restarts ``Π`` but keeps ``R̂``
(the camera is the same).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ... import motion
from ...wire import TrackFrame

__all__ = ["cwna_noise", "accepted_measurement", "NoiseEstimator"]

_I = np.eye(2)


def cwna_noise(dt: float, q: float) -> np.ndarray:
    """Continuous white-noise acceleration process noise over ``dt`` s, density ``q``
    (mm²/s³): ``Q = q [[Δt³/3, Δt²/2], [Δt²/2, Δt]]``. Unlike the trackers' piecewise-constant
    model its effect does not depend on how the interval is cut, which matters for one filter
    fed by two asynchronous cameras."""
    return q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


def accepted_measurement(frame: TrackFrame) -> float | None:
    """The frame's raw depth ``z`` (mm) if its tracker used it: an update (``K`` given) or a
    tracker's first frame (``seq`` 0, the filter starts at ``z``); None for a predict-only or
    gated-out (5σ) frame."""
    if frame.z is None or (frame.K is None and frame.seq != 0):
        return None
    return float(frame.z)


@dataclass(slots=True)
class _Local:
    """One tracker's innovation chain and the forgetting sums of its camera."""

    src: str = ""
    seq: int = -1
    t: float = -math.inf
    x: np.ndarray = field(default_factory=lambda: np.zeros(2))
    Pi: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    chained: bool = False
    k: int = 0  # innovations since the chain (re)started
    sw: float = 0.0  # Σ w
    sv: float = 0.0  # Σ w (ν² − H Π⁻ Hᵀ)
    n: int = 0


class NoiseEstimator:
    """``R̂`` per sensor from the tracker innovations (module docstring).

    Parameters
    ----------
    q : float, mm²/s³, density of the motion model used for ``Π`` (central's quiet model)
    window_s : float, s, time constant of the exponential forgetting
    prior_samples : float, weight of the declared ``R`` at the start, in innovations
    clip : float, ``ν²`` is clipped at ``clip · (H Π⁻ Hᵀ + R̂)``
    floor : float, ``R̂ ≥ floor · R`` (never trust a camera more than ``1/floor`` times its
        declared precision: frames whose ``z`` equals the track give ``ν ≡ 0``)
    settle : int, innovations skipped after a chain (re)starts: the tracker's start-up
        ``P₀`` (σ = 100 mm/s on the rate) dominates ``Π`` then, and the head's real rate is
        nearer 0, so ``H Π⁻ Hᵀ`` would be overstated and ``R̂`` biased low
    """

    def __init__(
        self,
        *,
        q: float,
        window_s: float = 30.0,
        prior_samples: float = 5.0,
        clip: float = 16.0,
        floor: float = 0.1,
        settle: int = 30,
    ) -> None:
        if not (q >= 0 and window_s > 0 and prior_samples > 0 and clip > 1):
            raise ValueError(
                f"noise estimator: expected q >= 0, window_s > 0, prior_samples > 0,"
                f" clip > 1; found {q!r}, {window_s!r}, {prior_samples!r}, {clip!r}"
            )
        self.q, self.window_s = float(q), float(window_s)
        self.prior, self.clip, self.floor = float(prior_samples), float(clip), float(floor)
        self.settle = int(settle)
        self._s: dict[str, _Local] = {}
        self._declared: dict[str, float] = {}

    def R(self, sensor: str, declared: float | None = None) -> float:
        """``R̂`` (mm²) of ``sensor``; the declared ``R`` (of its frames, or ``declared``) before
        any frame."""
        s = self._s.get(sensor)
        dec = self._declared.get(sensor, declared if declared is not None else math.nan)
        if s is None or s.sw <= 0:
            return dec
        return max(self.floor * dec if math.isfinite(dec) else 1e-3, s.sv / s.sw)

    def samples(self, sensor: str) -> int:
        """Innovations seen for ``sensor``."""
        s = self._s.get(sensor)
        return 0 if s is None else s.n

    def add(self, frame: TrackFrame) -> None:
        """Take one accepted frame of a tracker (newer than the last of its sensor)."""
        self._declared[frame.sensor] = float(frame.R)
        s = self._s.get(frame.sensor)
        if s is None:  # the declared R as a prior, forgotten like the data
            s = self._s[frame.sensor] = _Local(sw=self.prior, sv=self.prior * float(frame.R))
        x = np.array(frame.x, dtype=float)
        R = self.R(frame.sensor)
        consecutive = (
            s.chained and frame.src == s.src and frame.seq == s.seq + 1 and frame.t_capture > s.t
        )
        if not consecutive:  # (re)start of the chain: the filter starts from its first z
            s.k = 0
            P = np.array(frame.P, dtype=float)
            s.Pi = np.diag([R, P[1, 1]]) if frame.K is None else P * (R / frame.R)
        else:
            dt = frame.t_capture - s.t
            F = motion.transition(dt)
            Pi = F @ s.Pi @ F.T + cwna_noise(dt, self.q)
            if frame.z is not None and frame.K is not None:
                s.k += 1
                if s.k > self.settle:
                    nu = frame.z - float(F[0] @ s.x)
                    h = float(Pi[0, 0])
                    lam = math.exp(-dt / self.window_s)
                    s.sw = lam * s.sw + 1.0
                    s.sv = lam * s.sv + min(nu * nu, self.clip * (h + R)) - h
                    s.n += 1
                K = np.array(frame.K, dtype=float)
                A = _I - np.outer(K, motion.H[0])
                Pi = A @ Pi @ A.T + self.R(frame.sensor) * np.outer(K, K)
            s.Pi = Pi
        s.src, s.seq, s.t, s.x, s.chained = frame.src, frame.seq, frame.t_capture, x, True
