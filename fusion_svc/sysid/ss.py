"""Innovations state space by N4SID, and the singular values that guide the order.

Model::

    x(k+1) = A x(k) + B u(k) + K e(k),   y(k) = C x(k) + e(k)      (D = 0: one sample delay)

Subspace identification (Van Overschee & De Moor's N4SID, unit weights), horizon ``i``:

1. block-Hankel matrices of past and future data, ``W_p = [U_p; Y_p]`` (rows ``k−i … k−1``)
   and ``U_f``, ``Y_f`` (rows ``k … k+i−1``), one column per time ``k``;
2. oblique projection of the future outputs onto the past along the future inputs,
   ``O = Y_f /_{U_f} W_p = L_w W_p`` with ``[L_w, L_u] = Y_f [W_p; U_f]⁺``;
3. SVD ``O = U S Vᵀ``: the singular values (:func:`hankel_singular_values`) fall after the
   system's order; with order n, the extended observability matrix is ``Γ = U₁ S₁^{1/2}``
   and the state sequence ``X̂ = S₁^{1/2} V₁ᵀ`` (one column per time — a Kalman-filter state
   estimate from the past window);
4. least squares ``x̂(k+1) = A x̂(k) + B u(k) + w(k)``, ``y(k) = C x̂(k) + v(k)``;
5. the Kalman gain from the residual covariances ``[Q S; Sᵀ R]`` through the discrete
   algebraic Riccati equation ``P = A P Aᵀ + Q − (A P Cᵀ + S)(C P Cᵀ + R)⁻¹(…)ᵀ``,
   ``K = (A P Cᵀ + S)(C P Cᵀ + R)⁻¹``.

Noise-free data from an order-n system (n ≤ i) give its poles and transfer function to
numerical precision. The result is converted to polynomial form (:class:`PolyModel`) for
prediction and scoring; the state-space matrices are kept in ``PolyModel.ss``.

N4SID alone is consistent only as the horizon grows past the plant's memory; for the bladder
(poles at |z| ≈ 0.994, a time constant of ~170 samples) with white measurement noise a
practical horizon leaves it biased. :func:`ss_pem` therefore refines it, as MATLAB's ``ssest``
does: prediction-error minimisation of the innovations model in observer canonical form
(the ``PolyModel.to_ss`` form; parameters ``A``'s first column, ``B`` and ``K``, 3n in all),
started from the N4SID estimate and from the Hannan–Rissanen start (the lower cost wins). In
that parameterisation the predictor is exactly the ARMAX one, so when the Hannan–Rissanen start
wins the ``ss`` row equals the ``armax`` row; the raw subspace estimate is the ``n4sid`` row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ConfigError
from .armax import _stabilise, armax
from .arx import _check
from .polymodel import PolyModel

__all__ = [
    "SubspaceData",
    "subspace_data",
    "hankel_singular_values",
    "n4sid",
    "ss_to_poly",
    "ss_pem",
]


def _hankel(x: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Rows ``x(start + r + c)`` for r < rows, c < cols."""
    return np.stack([x[start + r : start + r + cols] for r in range(rows)])


@dataclass(frozen=True, slots=True)
class SubspaceData:
    """The SVD of the oblique projection, shared by every order (step 1–3)."""

    U: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    u: np.ndarray
    y: np.ndarray
    horizon: int


def subspace_data(u: np.ndarray, y: np.ndarray, *, horizon: int = 15) -> SubspaceData:
    """Steps 1–3 of N4SID for horizon ``i`` (block rows of past and future)."""
    u, y = _check(u, y, 1)
    i = int(horizon)
    j = y.size - 2 * i + 1
    if i < 2 or j < 4 * (2 * i + i):
        raise ConfigError(
            f"n4sid horizon {i}: needs at least {12 * i + 2 * i} samples, found {y.size}"
        )
    Wp = np.vstack([_hankel(u, 0, i, j), _hankel(y, 0, i, j)])
    Uf = _hankel(u, i, i, j)
    Yf = _hankel(y, i, i, j)
    Z = np.vstack([Wp, Uf])
    L, *_ = np.linalg.lstsq(Z.T, Yf.T, rcond=None)  # Yf ≈ Lᵀ Z
    Lw = L[: 2 * i].T
    # O: the oblique projection, named as in the docstring and the N4SID literature
    O = Lw @ Wp  # noqa: E741
    U, s, Vt = np.linalg.svd(O, full_matrices=False)
    return SubspaceData(U=U, s=s, Vt=Vt, u=u, y=y, horizon=i)


def hankel_singular_values(data: SubspaceData) -> np.ndarray:
    """Singular values of the oblique projection, largest first (MATLAB n4sid's order plot)."""
    return data.s.copy()


def ss_to_poly(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c) of ``y = C(zI − A)⁻¹B u + (C(zI − A)⁻¹K + 1) e`` in powers of ``q⁻¹``.

    Uses ``det(zI − A + M) − det(zI − A) `` identities: for a rank-one ``M = v C``,
    ``C (zI − A)⁻¹ v = [det(zI − A + v C) − det(zI − A)] / det(zI − A)``.
    """
    a = np.real(np.poly(A))
    b = np.real(np.poly(A - B @ C)) - a  # numerator of C(zI−A)⁻¹B: leading 0
    c = np.real(np.poly(A - K @ C))  # det(zI − A + K C) = a + numerator of K part
    return a, np.r_[0.0, b[1:]], c


def n4sid(data: SubspaceData, n: int) -> PolyModel:
    """Order-``n`` innovations model from :func:`subspace_data` (steps 4–5); ``3n`` parameters.

    Raises :class:`ConfigError` if ``n`` exceeds the horizon.
    """
    if not 1 <= n <= data.horizon:
        raise ConfigError(
            f"n4sid order {n}: expected 1..{data.horizon} (the horizon); raise --horizon"
        )
    i = data.horizon
    X = np.sqrt(data.s[:n])[:, None] * data.Vt[:n]  # states at k = i … i+j−1
    j = X.shape[1]
    uk = data.u[i : i + j]
    yk = data.y[i : i + j]
    X0, X1 = X[:, :-1], X[:, 1:]
    reg = np.vstack([X0, uk[None, :-1]])
    AB, *_ = np.linalg.lstsq(reg.T, X1.T, rcond=None)
    AB = AB.T
    A, B = AB[:, :n], AB[:, n:]
    Ct, *_ = np.linalg.lstsq(X0.T, yk[:-1], rcond=None)
    C = Ct.reshape(1, n)
    W = X1 - AB @ reg
    V = yk[:-1] - (C @ X0)[0]
    m = W.shape[1]
    Q = W @ W.T / m
    R = float(V @ V) / m
    S = (W @ V).reshape(n, 1) / m
    try:
        P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, np.array([[R]]), s=S)
        K = (A @ P @ C.T + S) / float((C @ P @ C.T).item() + R)
    except (np.linalg.LinAlgError, ValueError):
        K = np.zeros((n, 1))  # noise-free data (Q, R ≈ 0): the output-error predictor
    a, b, c = ss_to_poly(A, B, C, K)
    return PolyModel(
        a=a,
        b=b,
        c=c,
        structure="n4sid",
        noise_var=R,
        n_params=3 * n,
        ss=(A, B, C, K),
        info={"horizon": i},
    )


def ss_pem(data: SubspaceData, n: int) -> PolyModel:
    """Innovations state space of order ``n`` by PEM, started from N4SID (see the module notes).

    The prediction-error search is run from the N4SID estimate and from the Hannan–Rissanen
    start, and the lower cost wins (``info['start']`` says which): with slow poles and a low
    signal-to-noise ratio the N4SID start can lie in another basin. Returns a PolyModel
    (structure ``'ss'``) with ``ss`` = (A, B, C, K) in observer canonical form.
    """
    start = n4sid(data, n)
    c0 = _stabilise(start.c)
    from_n4sid = armax(data.u, data.y, n, theta0=np.r_[start.a[1:], start.b[1:], c0[1:]])
    from_hr = armax(data.u, data.y, n)
    pem, which = (
        (from_n4sid, "n4sid")
        if from_n4sid.noise_var <= from_hr.noise_var
        else (from_hr, "hannan-rissanen")
    )
    canon = PolyModel(
        a=pem.a, b=pem.b, c=pem.c, structure="ss", noise_var=pem.noise_var, n_params=3 * n
    )
    return PolyModel(
        a=pem.a,
        b=pem.b,
        c=pem.c,
        structure="ss",
        noise_var=pem.noise_var,
        n_params=3 * n,
        ss=canon.to_ss(),
        info={
            "start": which,
            "horizon": data.horizon,
            "cost_from_n4sid": from_n4sid.noise_var,
            "cost_from_hannan_rissanen": from_hr.noise_var,
        },
    )
