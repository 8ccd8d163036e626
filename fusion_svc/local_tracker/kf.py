"""The local Kalman filter of one camera, on ``x = [d, ḋ]`` (mm, mm/s).

Constant-velocity model (:mod:`fusion_svc.motion`), ``Δt`` from the capture timestamps:

.. math::

    x_{k|k-1} = F x,\\quad P_{k|k-1} = F P F^T + Q,\\qquad
    F = \\begin{bmatrix}1 & Δt\\\\ 0 & 1\\end{bmatrix},\\quad
    Q = σ_a^2 \\begin{bmatrix}Δt^4/4 & Δt^3/2\\\\ Δt^3/2 & Δt^2\\end{bmatrix}

    y = z - H x,\\quad S = H P H^T + R,\\quad K = P H^T S^{-1},\\quad
    x^+ = x + K y,\\quad P^+ = (I - KH) P (I - KH)^T + K R K^T

with ``H = [1, 0]``, ``σ_a² = TrackerConfig.sigma_a2`` (2000 mm²/s⁴) and
``R = SensorConfig.R_mm2`` (70 mm² Xbox, 60 mm² v2). The arithmetic is filterpy's
``KalmanFilter`` (Joseph-form update), written out here operation for operation in numpy
(the results are bit-identical, checked against filterpy in the tests): importing filterpy
imports all of it, ``scipy.stats`` included, which was most of a tracker's start-up time.
This module keeps it pure: every step takes a :class:`TrackState` and returns a new one.

The filter starts at the first measurement ``z₀``: ``x₀ = [z₀, 0]``,
``P₀ = diag(P0_DIAG) = diag(100 mm², 10⁴ mm²/s²)`` — σ = 10 mm on the depth (about one
measurement's noise) and σ = 100 mm/s on the rate (the head is at rest, its rate unknown).

Innovation gating (``gate_nis``, ``TrackerConfig.gate_nis`` = 25 by default): a measurement
whose normalised innovation squared ``ν = y²/S`` exceeds the threshold is rejected (the state
is the prediction, flagged ``rejected``). ν is χ²(1) for a consistent filter: ν > 9 is a 3σ
outlier (p ≈ 0.27 %), ν > 25 a 5σ one (p ≈ 6·10⁻⁷). A rejected frame counts as not measured,
so persistent rejections lead to ``lost`` and a re-initialisation — a real jump is followed
after ``lost_after_s``, never ignored for ever.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import motion
from ..config import SensorConfig, TrackerConfig

__all__ = ["P0_DIAG", "TrackState", "LocalKF"]

#: initial covariance diagonal (mm², mm²/s²)
P0_DIAG = (100.0, 1.0e4)

Vec2 = tuple[float, float]
Mat2 = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True, slots=True)
class TrackState:
    """The local track after a step.

    Attributes
    ----------
    x : (d, ḋ), mm and mm/s
    P : 2×2 covariance, nested tuples (mm², mm²/s, mm²/s²)
    t : float, s, the capture time the state refers to
    K : (k_d, k_ḋ) or None, the gain of the update that made this state (None: predict only)
    y : float or None, mm, the innovation ``z − Hx`` of that update
    S : float or None, mm², the innovation variance
    rejected : True if the update's measurement failed the innovation gate
    """

    x: Vec2
    P: Mat2
    t: float
    K: Vec2 | None = None
    y: float | None = None
    S: float | None = None
    rejected: bool = False

    @property
    def nis(self) -> float | None:
        """Normalised innovation squared ``y²/S`` of the update, or None."""
        return None if self.y is None or not self.S else self.y * self.y / self.S

    def x_array(self) -> np.ndarray:
        return np.array(self.x, dtype=float)

    def P_array(self) -> np.ndarray:
        return np.array(self.P, dtype=float)


def _vec(a: np.ndarray) -> Vec2:
    a = np.asarray(a, dtype=float).ravel()
    return float(a[0]), float(a[1])


def _mat(a: np.ndarray) -> Mat2:
    a = np.asarray(a, dtype=float)
    # symmetrise: the wire checks symmetry, and round-off must not make it fail
    b = 0.5 * (a[0, 1] + a[1, 0])
    return (float(a[0, 0]), b), (b, float(a[1, 1]))


class LocalKF:
    """Pure constant-velocity Kalman filter steps (filterpy's arithmetic, in numpy).

    Parameters
    ----------
    sigma_a2 : acceleration variance σ_a², mm²/s⁴ (> 0)
    R_mm2 : measurement variance, mm² (> 0)
    P0 : initial covariance diagonal (mm², mm²/s²)
    gate_nis : reject updates with ``y²/S`` above this (None: no gate)
    """

    def __init__(
        self, *, sigma_a2: float, R_mm2: float, P0: Vec2 = P0_DIAG, gate_nis: float | None = None
    ) -> None:
        for name, v in (
            ("sigma_a2", sigma_a2),
            ("R_mm2", R_mm2),
            ("P0[0]", P0[0]),
            ("P0[1]", P0[1]),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a finite number > 0, found {v!r}")
        if gate_nis is not None and not gate_nis > 0:
            raise ValueError(f"gate_nis: expected > 0 or None, found {gate_nis!r}")
        self.sigma_a2 = float(sigma_a2)
        self.R = float(R_mm2)
        self.P0 = (float(P0[0]), float(P0[1]))
        self.gate_nis = gate_nis
        self._H = np.asarray(motion.H, dtype=float).reshape(1, 2).copy()
        self._R = np.array([[self.R]])
        self._I = np.eye(2)

    @classmethod
    def from_config(cls, tracker_cfg: TrackerConfig, sensor_cfg: SensorConfig) -> LocalKF:
        """The filter with ``σ_a² = tracker_cfg.sigma_a2``, ``R = sensor_cfg.R_mm2`` and the
        gate ``tracker_cfg.gate_nis`` (0: none)."""
        return cls(
            sigma_a2=tracker_cfg.sigma_a2,
            R_mm2=sensor_cfg.R_mm2,
            gate_nis=tracker_cfg.gate_nis or None,
        )

    def init(self, z_mm: float, t: float) -> TrackState:
        """The state at the first measurement: ``x = [z, 0]``, ``P = diag(P0)``."""
        if not math.isfinite(z_mm):
            raise ValueError(f"z_mm: expected a finite depth, found {z_mm!r}")
        return TrackState((float(z_mm), 0.0), ((self.P0[0], 0.0), (0.0, self.P0[1])), float(t))

    def predict(self, s: TrackState, t: float) -> TrackState:
        """Predict ``s`` to capture time ``t`` (s); ``t < s.t`` is refused."""
        dt = t - s.t
        if not dt >= 0.0:
            raise ValueError(f"t: expected >= the state's time {s.t!r} s, found {t!r}")
        F = motion.transition(dt)
        x = np.dot(F, np.array([[s.x[0]], [s.x[1]]]))
        P = 1.0 * np.dot(np.dot(F, s.P_array()), F.T) + motion.process_noise(dt, self.sigma_a2)
        return TrackState(_vec(x), _mat(P), float(t))

    def update(self, s: TrackState, z_mm: float) -> TrackState:
        """Update ``s`` (already predicted to the measurement's time) with depth ``z_mm``.

        With a gate, an outlier (``y²/S > gate_nis``) leaves ``x, P`` unchanged and returns
        ``rejected=True`` with its ``y`` and ``S`` (no gain).
        """
        if not math.isfinite(z_mm):
            raise ValueError(f"z_mm: expected a finite depth, found {z_mm!r}")
        y = z_mm - s.x[0]
        S = s.P[0][0] + self.R
        if self.gate_nis is not None and y * y / S > self.gate_nis:
            return TrackState(s.x, s.P, s.t, None, float(y), float(S), True)
        H, R = self._H, self._R
        x, P = np.array([[s.x[0]], [s.x[1]]]), s.P_array()
        yv = np.array([[z_mm]]) - np.dot(H, x)
        PHT = np.dot(P, H.T)
        Sv = np.dot(H, PHT) + R
        K = np.dot(PHT, np.linalg.inv(Sv))
        x = x + np.dot(K, yv)
        I_KH = self._I - np.dot(K, H)
        P = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)
        return TrackState(_vec(x), _mat(P), s.t, _vec(K), float(yv.item()), float(Sv.item()))
