"""ARMAX by prediction-error minimisation.

Model (``n_a = n_b = n_c = n``, one sample of input delay)::

    A(q) y(k) = B(q) u(k) + C(q) e(k)

The estimate minimises the sum of squared one-step prediction errors

.. math::

    V(θ) = \\frac1N \\sum_k ε(k, θ)^2, \\qquad ε = \\frac{A}{C} y - \\frac{B}{C} u

with :func:`scipy.optimize.least_squares` (Levenberg–Marquardt) and the analytic Jacobian

.. math::

    \\frac{∂ε(k)}{∂a_i} = y_F(k-i), \\quad \\frac{∂ε(k)}{∂b_i} = -u_F(k-i), \\quad
    \\frac{∂ε(k)}{∂c_i} = -ε_F(k-i), \\qquad x_F = x / C(q).

Start: Hannan–Rissanen (a long ARX gives innovation estimates ê; then least squares of y on
lagged y, u and ê). C is kept minimum-phase (roots reflected into the unit circle), so the
predictor is stable.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from .arx import _check, arx, lagged
from .polymodel import PolyModel

__all__ = ["armax", "hannan_rissanen"]

log = logging.getLogger(__name__)


def _stabilise(c: np.ndarray) -> np.ndarray:
    """Reflect roots of C(z) outside (or on) the unit circle to 1/conj(root)."""
    r = np.roots(c)
    bad = np.abs(r) >= 1.0
    if not np.any(bad):
        return c
    r[bad] = 0.99 / np.conj(r[bad]) if np.any(np.abs(r[bad]) == 1.0) else 1.0 / np.conj(r[bad])
    return np.real(np.poly(r))


def hannan_rissanen(
    u: np.ndarray, y: np.ndarray, n: int, *, long_order: int | None = None
) -> np.ndarray:
    """Initial θ = [a₁…a_n, b₁…b_n, c₁…c_n] by the two-stage Hannan–Rissanen method."""
    m = long_order or max(4 * n, 20)
    long = arx(u, y, m)
    e = lfilter(long.a, [1.0], y) - lfilter(long.b, [1.0], u)  # ê = A_long y − B_long u
    e[:m] = 0.0
    start = m + n
    phi = np.hstack([-lagged(y, n, start), lagged(u, n, start), lagged(e, n, start)])
    theta, *_ = np.linalg.lstsq(phi, y[start:], rcond=None)
    c = _stabilise(np.r_[1.0, theta[2 * n :]])
    return np.r_[theta[: 2 * n], c[1:]]


def _split(theta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.r_[1.0, theta[:n]], np.r_[0.0, theta[n : 2 * n]], np.r_[1.0, theta[2 * n :]]


def _residual(theta: np.ndarray, u: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    a, b, c = _split(theta, n)
    with np.errstate(all="ignore"):
        e = lfilter(a, c, y) - lfilter(b, c, u)
    if not np.all(np.isfinite(e)):
        return np.full_like(y, 1e150)
    return e


def _jacobian(theta: np.ndarray, u: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    a, b, c = _split(theta, n)
    with np.errstate(all="ignore"):
        e = lfilter(a, c, y) - lfilter(b, c, u)
        yf = lfilter([1.0], c, y)
        uf = lfilter([1.0], c, u)
        ef = lfilter([1.0], c, e)
    J = np.zeros((y.size, 3 * n))
    for i in range(1, n + 1):
        J[i:, i - 1] = yf[:-i]
        J[i:, n + i - 1] = -uf[:-i]
        J[i:, 2 * n + i - 1] = -ef[:-i]
    if not np.all(np.isfinite(J)):
        J[~np.isfinite(J)] = 0.0
    return J


def armax(
    u: np.ndarray, y: np.ndarray, n: int, *, theta0: np.ndarray | None = None, max_nfev: int = 200
) -> PolyModel:
    """Prediction-error ARMAX of order ``n`` (``3n`` parameters).

    Parameters
    ----------
    u, y : input and output (deviations), same length
    n : order (``n_a = n_b = n_c``)
    theta0 : optional start ``[a, b, c]`` coefficients (default: Hannan–Rissanen)
    max_nfev : iteration limit of the optimiser

    Returns
    -------
    PolyModel; ``noise_var`` is V(θ̂); ``info`` has the optimiser's ``nfev`` and ``status``.
    """
    u, y = _check(u, y, n)
    theta = hannan_rissanen(u, y, n) if theta0 is None else np.asarray(theta0, dtype=float)
    res = None
    for _ in range(3):  # re-run after reflecting an unstable C back inside the unit circle
        res = least_squares(
            _residual,
            theta,
            jac=_jacobian,
            args=(u, y, n),
            method="lm",
            max_nfev=max_nfev,
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
        )
        a, b, c = _split(res.x, n)
        c_stable = _stabilise(c)
        if np.array_equal(c_stable, c):
            break
        log.debug("armax order %d: C had roots outside the unit circle; reflected", n)
        theta = np.r_[res.x[: 2 * n], c_stable[1:]]
    a, b, c = _split(res.x, n)
    c = _stabilise(c)
    e = lfilter(a, c, y) - lfilter(b, c, u)
    return PolyModel(
        a=a,
        b=b,
        c=c,
        structure="armax",
        noise_var=float(np.mean(e * e)),
        n_params=3 * n,
        info={"nfev": int(res.nfev), "status": int(res.status)},
    )
