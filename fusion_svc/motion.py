"""Constant-velocity motion model of the head depth, shared by the local trackers and central.

State ``x = [d, ḋ]`` (mm, mm/s). With the discrete white-noise acceleration model of variance
``q = σ_a²`` (mm²/s⁴; the discrete white-noise-acceleration form, acceleration constant
over each step):

.. math::

    F(Δt) = \\begin{bmatrix} 1 & Δt \\\\ 0 & 1 \\end{bmatrix},\\qquad
    Q(Δt) = q \\begin{bmatrix} Δt^4/4 & Δt^3/2 \\\\ Δt^3/2 & Δt^2 \\end{bmatrix}

This is the model of the original tracker programs (q = 2000).
"""

import numpy as np

__all__ = ["transition", "process_noise", "predict", "H"]

#: measurement matrix: the cameras measure depth only
H = np.array([[1.0, 0.0]])


def transition(dt: float) -> np.ndarray:
    """F(Δt) for a time step ``dt`` in seconds."""
    return np.array([[1.0, dt], [0.0, 1.0]])


def process_noise(dt: float, q: float) -> np.ndarray:
    """Q(Δt) for a time step ``dt`` (s) and acceleration variance ``q`` (σ_a², mm²/s⁴)."""
    dt2 = dt * dt
    return q * np.array([[dt2 * dt2 / 4.0, dt2 * dt / 2.0], [dt2 * dt / 2.0, dt2]])


def predict(x: np.ndarray, P: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Predict ``(x, P)`` forward by ``dt`` seconds (``dt`` may be 0; negative is refused).

    Returns new arrays: ``x' = F x``, ``P' = F P Fᵀ + Q``.
    """
    if not dt >= 0.0:
        raise ValueError(f"dt: expected >= 0 s, found {dt!r}")
    F = transition(dt)
    return F @ x, F @ P @ F.T + process_noise(dt, q)
