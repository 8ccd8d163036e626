r"""Hammerstein model: a static valve map followed by the linear model.

.. math::

    v(k) = f(u(k);\, u_d, u_s, j), \qquad A(q) y(k) = B(q) v(k) + C(q) e(k)

with ``f`` the dead band + saturation map of :class:`fusion_svc.model.DeadBandSaturation`
(``u`` in absolute mA: the valve does not know the operating point).

Fitting: both parts minimise the same prediction-error cost

.. math::

    V(p, θ) = \frac1N \sum_k ε(k)^2, \qquad
    ε = \frac{A}{C} y - \frac{B}{C} [f(u; p) - \bar v]

by alternation. Start from the identity map and ARMAX; then, per sweep, (1) with A and C fixed,
ε is linear in b, so for each candidate map p the best B is a least-squares fit and the map is
chosen by a grid over ``u_d`` × ``u_s`` × ``j`` refined by Nelder–Mead within bounds
(``u_d`` between the smallest input and the median, ``u_s`` between the median and the largest:
at least half the data must lie between the two corners); (2) with the map fixed, ARMAX
(prediction-error) re-estimates A, B, C. ARMAX restarts from its own initial estimate, so V
can rise from one sweep to the next: the sweep with the lowest V is kept. ``B`` absorbs the
map's gain, so ``f`` has slope 1. ``u_s`` is identifiable only if the data exceed it; otherwise it
is reported at the largest input seen (``info['saturation_seen'] = False``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.signal import lfilter

from ..model import DeadBandSaturation
from .armax import armax
from .arx import _check, lagged
from .polymodel import PolyModel

__all__ = ["DeviationMap", "hammerstein", "N_MAP_PARAMS"]

#: parameters of the input map (dead band, saturation, jump)
N_MAP_PARAMS = 3


@dataclass(frozen=True, slots=True)
class DeviationMap:
    """``f`` on deviations: ``v_dev = f(u_dev + u_offset) − v_offset`` (mA); ``f`` is any map
    with ``apply(u)`` (:class:`DeadBandSaturation`, or
    :class:`fusion_svc.sysid.polymap.PolynomialMap`)."""

    f: DeadBandSaturation
    u_offset: float
    v_offset: float

    def __call__(self, u_dev: np.ndarray) -> np.ndarray:
        return self.f.apply(np.asarray(u_dev) + self.u_offset) - self.v_offset


def _b_fit(v: np.ndarray, yf: np.ndarray, c: np.ndarray, n: int) -> tuple[float, np.ndarray]:
    """Best B for fixed A, C: ε = A y/C − B (v/C) is linear in b; returns (V, b)."""
    vf = lfilter([1.0], c, v - v.mean())
    phi = lagged(vf, n, n)
    b, *_ = np.linalg.lstsq(phi, yf[n:], rcond=None)
    e = yf[n:] - phi @ b
    return float(e @ e) / e.size, b


def hammerstein(
    u: np.ndarray, y: np.ndarray, n: int, *, u_offset: float = 0.0, grid: int = 41, sweeps: int = 3
) -> PolyModel:
    """Fit a dead band + saturation map and an order-``n`` ARMAX linear part.

    Parameters
    ----------
    u, y : detrended input (mA) and output; ``u + u_offset`` is the absolute current
    n : order of the linear part
    u_offset : mA, the mean removed from ``u``
    grid : number of dead-band candidates in the coarse search (half as many saturations)
    sweeps : rounds of (map search with A, C fixed) → (ARMAX with the map fixed)

    Returns
    -------
    PolyModel (structure ``'hammerstein'``) whose ``nonlinearity`` is a :class:`DeviationMap`;
    ``n_params = 3n + 3``; ``info`` has the map and whether saturation was seen.
    """
    u, y = _check(u, y, n)
    ua = u + u_offset
    lo, mid, top = max(float(ua.min()), 0.0), float(np.median(ua)), float(ua.max())
    history = []
    best_fit = None  # (V, map, linear part) of the best sweep: ARMAX restarts, V may rise
    d_grid = np.linspace(lo, mid, grid)
    s_grid = np.linspace(mid, top, max(grid // 2, 3))
    f = DeadBandSaturation(dead_band_mA=lo, saturation_mA=top, jump=0.0)  # start: no map
    lin = armax(ua - ua.mean(), y, n)
    for _ in range(sweeps):
        yf = lfilter(lin.a, lin.c, y)

        def cost(p: np.ndarray) -> float:
            d, s, j = float(p[0]), float(p[1]), float(p[2])
            if not (lo <= d <= mid <= s <= top and s > d and 0.0 <= j <= 1.0):
                return np.inf
            # yf and lin are this sweep's: cost is called only within it (grid, then simplex)
            return _b_fit(DeadBandSaturation(d, s, j).apply(ua), yf, lin.c, n)[0]  # noqa: B023

        candidates = [
            (cost(np.array([d, s, j])), d, s, j)
            for d in d_grid
            for s in s_grid
            for j in (0.0, 0.5, 1.0)
            if s > d
        ]
        v0, d0, s0, j0 = min(candidates)
        dd, ds = d_grid[1] - d_grid[0], s_grid[1] - s_grid[0]
        x0 = np.array([min(d0, mid - 0.5 * dd), max(s0, mid + 0.5 * ds), j0])
        simplex = np.array(
            [
                x0,
                x0 + [0.5 * dd, 0.0, 0.0],
                x0 - [0.0, 0.5 * ds, 0.0],
                x0 + [0.0, 0.0, 0.25 if j0 < 1.0 else -0.25],
            ]
        )
        best = minimize(
            cost,
            x0,
            method="Nelder-Mead",
            bounds=[(lo, mid), (mid, top), (0.0, 1.0)],
            options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-14, "maxiter": 400},
        )
        p = best.x if best.fun <= v0 else np.array([d0, s0, j0])
        f = DeadBandSaturation(
            dead_band_mA=float(p[0]), saturation_mA=float(p[1]), jump=float(p[2])
        )
        v = f.apply(ua)
        lin = armax(v - v.mean(), y, n)
        history.append(lin.noise_var)
        if best_fit is None or lin.noise_var < best_fit[0]:
            best_fit = (lin.noise_var, f, lin)
    _, f, lin = best_fit if best_fit is not None else (None, f, lin)
    v = f.apply(ua)
    vmap = DeviationMap(f=f, u_offset=u_offset, v_offset=float(v.mean()))
    return PolyModel(
        a=lin.a,
        b=lin.b,
        c=lin.c,
        structure="hammerstein",
        noise_var=lin.noise_var,
        n_params=3 * n + N_MAP_PARAMS,
        nonlinearity=vmap,
        info={
            "dead_band_mA": f.dead_band_mA,
            "saturation_mA": f.saturation_mA,
            "jump": f.jump,
            "saturation_seen": bool(f.saturation_mA < top - 1e-9),
            "cost_per_sweep": history,
        },
    )
