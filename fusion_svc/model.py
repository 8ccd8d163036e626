"""The plant's linear model: x(k+1) = A x + B u + K e, y = C x + D u + e.

Shared by the simulated testbed (:mod:`fusion_svc.sim.plant`), the controller
(:mod:`fusion_svc.central`) and the identification toolkit (:mod:`fusion_svc.sysid`), which
writes the ``model.toml`` files this module reads. Units: y in metres, u in mA, Ts in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LinearModel", "PUBLISHED"]


@dataclass(frozen=True, slots=True)
class LinearModel:
    """x(k+1) = A x + B u, y = C x (+ D u), innovations gain K; y in metres, u in mA."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    ts: float
    K: np.ndarray | None = None
    D: float = 0.0

    @property
    def dc_gain_m_per_mA(self) -> float:
        """Steady-state ``y/u``: C (I − A)⁻¹ B + D, metres per mA."""
        n = self.A.shape[0]
        return float((self.C @ np.linalg.solve(np.eye(n) - self.A, self.B)).item() + self.D)

    def steady_state(self, u: float) -> np.ndarray:
        """State x with x = A x + B u."""
        n = self.A.shape[0]
        return np.linalg.solve(np.eye(n) - self.A, self.B[:, 0] * u)


#: the testbed's published identified model
PUBLISHED = LinearModel(
    A=np.array([[0.0, 1.0], [-0.9883, 1.988]]),
    B=np.array([[-3.03e-7], [-4.254e-7]]),
    C=np.array([[1.0, 0.0]]),
    ts=0.048,
    K=np.array([[0.9253], [0.9604]]),
)
