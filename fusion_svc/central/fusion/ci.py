"""``ci``: covariance intersection, a fused covariance consistent for any unknown correlation.

.. math::

    P_F^{-1} = ω P_1^{-1} + (1 - ω) P_2^{-1},\\qquad
    x_F = P_F \\big(ω P_1^{-1} x_1 + (1 - ω) P_2^{-1} x_2\\big),\\qquad ω ∈ [0, 1]

``ω`` minimises ``det P_F`` (default) or ``tr P_F``. For 2×2 matrices ``det(P_F⁻¹)`` is a
quadratic in ω, ``det(I₂ + ω (I₁ − I₂))``, maximised in closed form on [0, 1]; the trace
criterion is minimised numerically (bounded scalar search).
"""

from __future__ import annotations

import numpy as np

from .base import TwoTrackFuser

__all__ = ["CovarianceIntersectionFuser", "ci_fuse", "ci_omega"]


def ci_omega(P1: np.ndarray, P2: np.ndarray, *, criterion: str = "det") -> float:
    """ω ∈ [0, 1] minimising ``det`` or ``trace`` of the CI covariance of two 2×2 tracks."""
    I1, I2 = np.linalg.inv(P1), np.linalg.inv(P2)
    if criterion == "det":
        D = I1 - I2
        # det(I2 + ω D) = det I2 + ω·tr(adj(I2) D) + ω²·det D  (2×2)
        adj = np.array([[I2[1, 1], -I2[0, 1]], [-I2[1, 0], I2[0, 0]]])
        a, b, c = np.linalg.det(D), np.trace(adj @ D), np.linalg.det(I2)
        cands = [0.0, 1.0]
        if a < 0:  # concave: interior maximum at the vertex
            cands.append(min(1.0, max(0.0, -b / (2 * a))))
        return float(max(cands, key=lambda w: c + b * w + a * w * w))
    if criterion == "trace":
        from scipy.optimize import minimize_scalar

        res = minimize_scalar(
            lambda w: np.trace(np.linalg.inv(w * I1 + (1 - w) * I2)),
            bounds=(0.0, 1.0),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return float(res.x)
    raise ValueError(f"criterion: expected 'det' or 'trace', found {criterion!r}")


def ci_fuse(
    x1: np.ndarray, P1: np.ndarray, x2: np.ndarray, P2: np.ndarray, *, criterion: str = "det"
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(x_F, P_F, ω)`` of the module docstring."""
    w = ci_omega(P1, P2, criterion=criterion)
    I1, I2 = np.linalg.inv(P1), np.linalg.inv(P2)
    P = np.linalg.inv(w * I1 + (1 - w) * I2)
    return P @ (w * I1 @ x1 + (1 - w) * I2 @ x2), P, w


class CovarianceIntersectionFuser(TwoTrackFuser):
    """CI fusion of the two tracks; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    criterion : ``det`` | ``trace``
    """

    def __init__(self, *, sigma_a2: float, criterion: str = "det") -> None:
        super().__init__(sigma_a2=sigma_a2)
        if criterion not in ("det", "trace"):
            raise ValueError(f"criterion: expected 'det' or 'trace', found {criterion!r}")
        self.criterion = criterion

    def _fuse_pair(
        self, t: float, x1: np.ndarray, P1: np.ndarray, x2: np.ndarray, P2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        x, P, _ = ci_fuse(x1, P1, x2, P2, criterion=self.criterion)
        return x, P
