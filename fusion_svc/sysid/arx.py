"""ARX by linear least squares.

Model (one sample of input delay, ``n_a = n_b = n``)::

    y(k) + a₁ y(k−1) + … + a_n y(k−n) = b₁ u(k−1) + … + b_n u(k−n) + e(k)

written as the linear regression ``y(k) = φ(k)ᵀ θ + e(k)`` with
``φ(k) = [−y(k−1) … −y(k−n), u(k−1) … u(k−n)]`` and solved by
``θ̂ = argmin Σ_{k=n}^{N−1} (y(k) − φ(k)ᵀ θ)²`` (:func:`numpy.linalg.lstsq`). Noise-free data
from an order-n ARX (or output-error) system with a persistently exciting input give the true
θ to numerical precision; with coloured noise (e.g. white noise on the output) the estimate is
biased — ARMAX is the remedy.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .polymodel import PolyModel

__all__ = ["lagged", "arx"]


def lagged(x: np.ndarray, n: int, start: int) -> np.ndarray:
    """Matrix whose row ``k − start`` is ``[x(k−1), …, x(k−n)]`` for k = start … N−1."""
    N = x.size
    return np.column_stack([x[start - i : N - i] for i in range(1, n + 1)])


def _check(
    u: np.ndarray, y: np.ndarray, n: int, *, min_ratio: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.shape != y.shape:
        raise ConfigError(
            f"input and output: expected the same length, found {u.size} and {y.size} samples"
        )
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"order: expected an integer >= 1, found {n!r}")
    if y.size < min_ratio * (2 * n + 1) + n:
        raise ConfigError(
            f"order {n}: {y.size} samples are too few (need at least {min_ratio * (2 * n + 1) + n})"
        )
    return u, y


def arx(u: np.ndarray, y: np.ndarray, n: int) -> PolyModel:
    """Least-squares ARX of order ``n`` (``2n`` parameters).

    Parameters
    ----------
    u, y : input and output sequences (same length; deviations from an operating point)
    n : model order

    Returns
    -------
    PolyModel with ``c = [1]+[0]*n``; ``noise_var`` is the mean squared equation error.
    """
    u, y = _check(u, y, n)
    phi = np.hstack([-lagged(y, n, n), lagged(u, n, n)])
    target = y[n:]
    theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
    e = target - phi @ theta
    a = np.concatenate([[1.0], theta[:n]])
    b = np.concatenate([[0.0], theta[n:]])
    c = np.concatenate([[1.0], np.zeros(n)])
    return PolyModel(
        a=a, b=b, c=c, structure="arx", noise_var=float(np.mean(e * e)), n_params=2 * n
    )
