"""The common form of every estimate: A(q) y = B(q) u + C(q) e, and what it predicts.

Polynomials in the delay operator ``q⁻¹`` (coefficient arrays, lowest power first)::

    A(q) = 1 + a₁ q⁻¹ + … + a_n q⁻ⁿ        (leading 1)
    B(q) =     b₁ q⁻¹ + … + b_n q⁻ⁿ        (leading 0: one sample of delay, no feed-through)
    C(q) = 1 + c₁ q⁻¹ + … + c_n q⁻ⁿ        (leading 1; C = 1 for ARX)

One-step-ahead predictor and pure simulation::

    ŷ(k|k−1) = (1 − A/C) y(k) + (B/C) u(k)          ε(k) = y(k) − ŷ(k|k−1) = (A y − B u)/C
    ŷ_sim(k) = (B/A) u(k)                           (+ the free response of an initial state)

The equivalent innovations state space is the observer canonical form (:meth:`PolyModel.to_ss`)::

    x(k+1) = A_o x(k) + b u(k) + (c − a) e(k),   y(k) = [1 0 … 0] x(k) + e(k)
    A_o = [[−a₁, 1, 0, …], [−a₂, 0, 1, …], …, [−a_n, 0, …, 0]]

Filtering is done by :func:`scipy.signal.lfilter` (C speed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

__all__ = ["PolyModel", "predict", "simulate", "residuals"]


@dataclass(frozen=True, slots=True)
class PolyModel:
    """An estimated model in polynomial form (data units: those of the detrended u and y).

    Attributes
    ----------
    a, b, c : coefficient arrays, length n+1 (see the module docstring)
    structure : ``'arx'`` | ``'armax'`` | ``'ss'`` | ``'hammerstein'``
    noise_var : float, variance of the one-step prediction error on the estimation data
    n_params : int, number of estimated parameters (the ``d`` of Akaike's FPE)
    ss : optional (A, B, C, K) of a state-space estimate this polynomial form came from
    nonlinearity : optional input map ``v = f(u)`` (Hammerstein), applied before B/A
    info : free-form notes (iterations, cost)
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    structure: str
    noise_var: float
    n_params: int
    ss: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    nonlinearity: object | None = None
    info: dict = field(default_factory=dict)

    @property
    def order(self) -> int:
        return len(self.a) - 1

    def poles(self) -> np.ndarray:
        """Roots of A(z) = zⁿ + a₁ zⁿ⁻¹ + … + a_n (discrete-time poles)."""
        return np.roots(self.a)

    def dc_gain(self) -> float:
        """B(1)/A(1), output units per input unit."""
        return float(np.sum(self.b) / np.sum(self.a))

    def is_stable(self) -> bool:
        return bool(np.all(np.abs(self.poles()) < 1.0))

    def input_of(self, u: np.ndarray) -> np.ndarray:
        """The signal that drives B/A: ``f(u)`` for a Hammerstein model, else ``u``."""
        if self.nonlinearity is None:
            return u
        return self.nonlinearity(u)  # type: ignore[operator]

    def to_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, K) in observer canonical form; D = 0."""
        if self.ss is not None:
            return self.ss
        n = self.order
        A = np.zeros((n, n))
        A[:, 0] = -self.a[1:]
        A[:-1, 1:] = np.eye(n - 1)
        B = self.b[1:].reshape(n, 1).astype(float)
        C = np.zeros((1, n))
        C[0, 0] = 1.0
        K = (self.c[1:] - self.a[1:]).reshape(n, 1)
        return A, B, C, K


def predict(model: PolyModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One-step-ahead prediction ŷ(k|k−1) from zero initial conditions."""
    v = model.input_of(u)
    return lfilter(model.c - model.a, model.c, y) + lfilter(model.b, model.c, v)


def residuals(model: PolyModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One-step prediction errors ε = (A y − B u)/C."""
    return y - predict(model, u, y)


def simulate(model: PolyModel, u: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
    """Pure simulation ŷ = (B/A) f(u).

    With ``y`` given, the initial state of the filter is chosen by least squares to match
    ``y`` (the free response is linear in it), as MATLAB's ``compare(…, 'InitialCondition',
    'e')`` does; it adds no information beyond the first few samples' transient.
    """
    v = model.input_of(u)
    forced = lfilter(model.b, model.a, v)
    if y is None:
        return forced
    n = model.order
    zeros = np.zeros_like(v)
    free = np.empty((v.size, n))
    for i in range(n):
        zi = np.zeros(n)
        zi[i] = 1.0
        free[:, i] = lfilter(model.b, model.a, zeros, zi=zi)[0]
    with np.errstate(all="ignore"):
        if not np.all(np.isfinite(free)) or not np.all(np.isfinite(forced)):
            return forced
        z, *_ = np.linalg.lstsq(free, y - forced, rcond=None)
    return forced + free @ z
