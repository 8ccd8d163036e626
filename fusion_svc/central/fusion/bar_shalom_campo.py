"""Bar-Shalom–Campo two-track fusion with the recursively carried cross-covariance.

With the two local tracks ``(x₁, P₁)``, ``(x₂, P₂)`` predicted to the control instant and
their cross-covariance ``P₁₂`` (:class:`~.crosscov.CrossCovariance`, from the
trackers' gains ``K_i`` sent in the frames, ``H`` and the common ``F``, ``Q``), the fused
estimate is the linear minimum-variance combination of the two (Bar-Shalom & Campo, 1986):

.. math::

    S = P_1 + P_2 - P_{12} - P_{12}^T,\\qquad W = (P_1 - P_{12}) S^{-1}

    x_F = x_1 + W (x_2 - x_1),\\qquad P_F = P_1 - (P_1 - P_{12}) S^{-1} (P_1 - P_{12})^T

With ``P₁₂ = 0`` this is the naive rule. One healthy sensor: its own track. This is the only
method that needs the cross-covariance, so it alone carries the recursion (on every frame it
keeps).
"""

from __future__ import annotations

import numpy as np

from ...config import SENSORS
from ...wire import TrackFrame
from .base import TwoTrackFuser
from .crosscov import CrossCovariance

__all__ = ["BarShalomCampoFuser", "bsc_fuse"]


def bsc_fuse(
    x1: np.ndarray, P1: np.ndarray, x2: np.ndarray, P2: np.ndarray, P12: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The fused ``(x_F, P_F)`` of the module docstring (a singular ``S``: track 1 as is)."""
    S = P1 + P2 - P12 - P12.T
    if np.linalg.cond(S) > 1e12:
        return x1.copy(), P1.copy()
    A = P1 - P12
    W = np.linalg.solve(S.T, A.T).T  # A S⁻¹
    return x1 + W @ (x2 - x1), P1 - W @ A.T


class BarShalomCampoFuser(TwoTrackFuser):
    """Two-track fusion with cross-covariance; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    sensors : the two sensors whose cross-covariance is carried (default both cameras)

    Attributes
    ----------
    cross : the carried :class:`~.crosscov.CrossCovariance` of the two tracks
    """

    def __init__(self, *, sigma_a2: float, sensors: tuple[str, str] = SENSORS) -> None:
        super().__init__(sigma_a2=sigma_a2)
        a, b = sorted(sensors)
        self.cross = CrossCovariance(a, b, sigma_a2=self.sigma_a2)

    def _accepted(self, frame: TrackFrame) -> None:
        self.cross.add(frame)

    def diagnostics(self) -> dict[str, object]:
        return {
            "noise_R_mm2": None,
            "cross_cov": {
                "tracker_restarts": self.cross.restarts,
                "gains_skipped": self.cross.skipped,
            },
        }

    def _fuse_pair(
        self, t: float, x1: np.ndarray, P1: np.ndarray, x2: np.ndarray, P2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return bsc_fuse(x1, P1, x2, P2, self.cross.at(t))
