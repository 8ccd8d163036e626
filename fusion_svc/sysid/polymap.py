r"""Hammerstein model with a low-order polynomial input map.

.. math::

    v(k) = f(u(k)) = u_c + s \sum_{i=1}^{p} α_i \left(\frac{u(k) - u_c}{s}\right)^i,
    \quad α_1 = 1, \qquad A(q) y(k) = B(q) v(k) + C(q) e(k)

``u`` in absolute mA, ``u_c`` the mean input (the operating point) and ``s`` the largest
deviation from it (so every basis term is of order ``s``); ``α_1 = 1`` because ``B`` carries
the gain. Fitting alternates, each step lowering the same prediction-error cost:

1. with ``A`` and ``C`` fixed, ``ε = (A/C) y − Σ_j Σ_i θ_{ji} q^{−j} (1/C) φ_i(u)``, with
   ``φ_i = s ((u − u_c)/s)^i`` and ``θ_{ji} = b_j α_i``, is linear in ``θ`` (the
   over-parametrised form of Bai, 1998): least squares gives ``θ``, its best rank-one
   approximation (SVD) gives ``b`` and ``α`` (scaled to ``α_1 = 1``);
2. with the map fixed, ARMAX (prediction error) re-estimates ``A``, ``B``, ``C``.

It suits a smooth valve characteristic (a gain that changes with the current); a dead band
is a corner, which a cubic only rounds off (use :func:`fusion_svc.sysid.hammerstein.hammerstein`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ..errors import ConfigError
from .armax import armax
from .arx import _check, lagged
from .hammerstein import DeviationMap
from .polymodel import PolyModel

__all__ = ["PolynomialMap", "hammerstein_poly"]


@dataclass(frozen=True, slots=True)
class PolynomialMap:
    """``v = u_c + s Σ α_i ((u − u_c)/s)^i`` (mA → flow-equivalent mA); ``alpha[0] = 1``.

    Attributes
    ----------
    alpha : tuple of floats, ``(α_1 = 1, α_2, …, α_p)``
    center_mA : ``u_c``, mA
    scale_mA : ``s`` > 0, mA
    range_mA : (low, high) input range the map was fitted on (its inverse is limited to it)
    """

    alpha: tuple[float, ...]
    center_mA: float
    scale_mA: float
    range_mA: tuple[float, float]

    def __post_init__(self) -> None:
        if not self.alpha or self.alpha[0] != 1.0:
            raise ConfigError(f"alpha: expected (1, α_2, …), found {self.alpha!r}")
        if not self.scale_mA > 0.0:
            raise ConfigError(f"scale_mA: expected > 0, found {self.scale_mA!r}")

    @property
    def degree(self) -> int:
        return len(self.alpha)

    def apply(self, u: np.ndarray | float) -> np.ndarray:
        """``v = f(u)`` elementwise, mA."""
        z = (np.asarray(u, dtype=float) - self.center_mA) / self.scale_mA
        return self.center_mA + self.scale_mA * sum(
            a * z ** (i + 1) for i, a in enumerate(self.alpha)
        )

    def is_monotone(self, points: int = 2001) -> bool:
        """True if ``f`` is strictly increasing on ``range_mA`` (so it has an inverse there)."""
        v = self.apply(np.linspace(*self.range_mA, points))
        return bool(np.all(np.diff(v) > 0.0))

    def inverse(self, v: np.ndarray | float, points: int = 2001) -> np.ndarray:
        """``u = f⁻¹(v)`` on ``range_mA`` by interpolation (clipped to the range).

        Raises ValueError when ``f`` is not increasing on the range (no inverse).
        """
        if not self.is_monotone(points):
            raise ValueError(
                f"polynomial map {self.alpha} is not increasing on {self.range_mA} mA: no inverse"
            )
        u = np.linspace(*self.range_mA, points)
        return np.interp(np.asarray(v, dtype=float), self.apply(u), u)


def _theta_fit(
    phi: list[np.ndarray], yf: np.ndarray, c: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``yf`` on the lagged, ``1/C``-filtered basis; rank-one split of θ.

    Returns ``(b, alpha)`` with ``alpha[0] = 1``.
    """
    cols = [lagged(lfilter([1.0], c, p - p.mean()), n, n) for p in phi]
    theta, *_ = np.linalg.lstsq(np.hstack(cols), yf[n:], rcond=None)
    t = theta.reshape(len(phi), n).T  # t[j, i] = b_j α_i
    U, S, Vt = np.linalg.svd(t, full_matrices=False)
    alpha = Vt[0] / Vt[0, 0]
    b = U[:, 0] * S[0] * Vt[0, 0]
    return b, alpha


def hammerstein_poly(
    u: np.ndarray, y: np.ndarray, n: int, *, u_offset: float = 0.0, degree: int = 3, sweeps: int = 3
) -> PolyModel:
    """Fit a polynomial input map of ``degree`` and an order-``n`` ARMAX linear part.

    Parameters
    ----------
    u, y : detrended input (mA) and output; ``u + u_offset`` is the absolute current
    n : order of the linear part
    u_offset : mA, the mean removed from ``u`` (the map's centre ``u_c``)
    degree : ``p`` ≥ 1 (1 is the linear model)
    sweeps : rounds of (map with A, C fixed) → (ARMAX with the map fixed)

    Returns
    -------
    PolyModel (structure ``'hammerstein-poly'``), ``nonlinearity`` a
    :class:`~fusion_svc.sysid.hammerstein.DeviationMap` around a :class:`PolynomialMap`;
    ``n_params = 3n + degree − 1``.
    """
    u, y = _check(u, y, n)
    if not isinstance(degree, (int, np.integer)) or not 1 <= degree <= 5:
        raise ConfigError(f"--poly-degree: expected an integer 1..5, found {degree!r}")
    ua = u + u_offset
    center = float(u_offset)
    scale = float(np.max(np.abs(ua - center))) or 1.0
    phi = [scale * ((ua - center) / scale) ** i for i in range(1, degree + 1)]
    f = PolynomialMap(
        alpha=(1.0,) + (0.0,) * (degree - 1),
        center_mA=center,
        scale_mA=scale,
        range_mA=(float(ua.min()), float(ua.max())),
    )
    lin = armax(ua - ua.mean(), y, n)
    history = []
    for _ in range(sweeps if degree > 1 else 0):
        _, alpha = _theta_fit(phi, lfilter(lin.a, lin.c, y), lin.c, n)
        f = PolynomialMap(
            alpha=(1.0,) + tuple(float(a) for a in alpha[1:]),
            center_mA=center,
            scale_mA=scale,
            range_mA=f.range_mA,
        )
        v = f.apply(ua)
        lin = armax(v - v.mean(), y, n)
        history.append(lin.noise_var)
    v = f.apply(ua)
    vmap = DeviationMap(f=f, u_offset=u_offset, v_offset=float(v.mean()))
    return PolyModel(
        a=lin.a,
        b=lin.b,
        c=lin.c,
        structure="hammerstein-poly",
        noise_var=lin.noise_var,
        n_params=3 * n + degree - 1,
        nonlinearity=vmap,
        info={
            "alpha": list(f.alpha),
            "center_mA": center,
            "scale_mA": scale,
            "monotone": f.is_monotone(),
            "cost_per_sweep": history,
        },
    )
