"""How a camera's depth error behaves in time: white noise plus a slow (Gauss–Markov) part.

The simulated cameras add *white* noise of the real cameras' static-target variance
(22.7 mm² Xbox at 700 mm, 11.5 mm² v2). The real static-target logs
(``../shared/data/srs2015/sensor_logs/static``) have that variance, but not that spectrum:
their errors stay correlated for seconds, so averaging removes far less of them than white
noise would. The check is the variance of the mean of ``n`` consecutive samples, which white
noise of variance σ² would make ``σ²/n`` (:func:`block_variance`).

The model fitted here (:func:`fit_white_gm`) is white noise of variance ``σ_w²`` plus a
first-order Gauss–Markov process ``b`` of variance ``σ_b²`` and time constant ``τ``
(``b_{k+1} = φ b_k + w_k``, ``φ = e^{−Δt/τ}``). The mean of ``m`` consecutive samples then has
variance ``V(m) = σ_w²/m + σ_b² g(m)``,

.. math::

    g(m) = \\frac{1}{m^2}\\left[m\\frac{1+φ}{1−φ} − \\frac{2φ(1−φ^m)}{(1−φ)^2}\\right],

and the sample variance (ddof 1) of ``N`` non-overlapping block means of width ``n``, taken
about their common mean, has expectation ``N/(N−1)·(V(n) − V(nN))`` exactly (the log's own
mean takes out what the blocks share). That is what is fitted, by weighted least squares in
``(σ_w², σ_b²)`` over a grid of ``τ`` up to the log's own length: each width's relative
residual weighted by ``√((N−1)/2)``, the inverse of the relative standard error of a variance
from ``N`` blocks (a width of 10 blocks is known to ±47 %, of 4489 to ±2 %). A
best ``τ`` at that top is not resolved: the log cannot tell a slower process from a drift,
and the fit says so (``tau_resolved`` False: ``slow_var`` is then what the log shows over its
length, and a slower process could be larger).

The logs have no timestamps; the trackers ran at "roughly 15–30 Hz" (data README), so ``Δt``
is an assumption (1/30 s by default) and ``τ`` scales with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .data import read_column

__all__ = [
    "STATIC_LOGS",
    "LOG_DEPTH_MM",
    "block_variance",
    "gm_mean_factor",
    "WhiteGM",
    "fit_white_gm",
    "tracker_accepted",
    "load_static_noise",
]

#: the raw face-depth logs of a static target, per sensor (data README, sensor_logs/static)
STATIC_LOGS = {"xbox360": "xbox_raw_face_depth_mm.csv", "kinect_v2": "v2_raw_face_depth_mm.csv"}
#: the depth each log was taken at (its median, mm)
LOG_DEPTH_MM = {"xbox360": 860.0, "kinect_v2": 651.0}
#: block widths (samples) of the variance curve
WIDTHS = (1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 300)


def block_variance(
    x: np.ndarray, widths: tuple[int, ...] = WIDTHS, *, min_blocks: int = 8
) -> list[tuple[int, int, float]]:
    """``(n, N, s²)`` per width ``n``: the sample variance (ddof 1) of the ``N`` means of
    non-overlapping blocks of ``n`` samples (the tail that does not fill a block is left out).
    Widths with fewer than ``min_blocks`` blocks are left out."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"block_variance: expected a 1-d finite series, found shape {x.shape}")
    out = []
    for n in widths:
        N = x.size // n
        if N >= max(2, min_blocks):
            out.append((n, N, float(np.var(x[: N * n].reshape(N, n).mean(axis=1), ddof=1))))
    return out


def gm_mean_factor(m: float | np.ndarray, phi: float) -> np.ndarray:
    """``g(m)``: the variance of the mean of ``m`` consecutive samples of a unit-variance
    Gauss–Markov process of lag-one correlation ``phi`` (0 ≤ phi < 1)."""
    m = np.asarray(m, dtype=float)
    if phi == 0.0:
        return 1.0 / m
    return (m * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**m) / (1 - phi) ** 2) / m**2


@dataclass(frozen=True, slots=True)
class WhiteGM:
    """A fitted error model: white ``white_var`` (mm²) plus Gauss–Markov ``slow_var`` (mm²)
    of time constant ``tau_s`` (s, at sample period ``dt_s``); ``tau_resolved`` is False when
    the best ``τ`` is at an end of the grid (at the top, the log's length: too short to tell a
    slower process from a drift; at the bottom: a slow part no slower than white noise) or
    there is no slow part; ``rel_rms`` the fit's relative rms residual (unweighted)."""

    white_var: float
    slow_var: float
    tau_s: float
    dt_s: float
    tau_resolved: bool
    rel_rms: float

    def mean_var(self, m: float | np.ndarray) -> np.ndarray:
        """Variance of the mean of ``m`` consecutive samples, mm²."""
        phi = math.exp(-self.dt_s / self.tau_s)
        return self.white_var / np.asarray(m, dtype=float) + self.slow_var * gm_mean_factor(m, phi)


def fit_white_gm(
    x: np.ndarray, *, dt_s: float = 1 / 30, taus_s: np.ndarray | None = None
) -> WhiteGM:
    """Fit :class:`WhiteGM` to the block-variance curve of ``x`` (see the module docstring).

    Raises
    ------
    ValueError
        a series too short for a curve of at least four widths, or one that does not vary.
    """
    x = np.asarray(x, dtype=float)
    curve = block_variance(x)
    if len(curve) < 4:
        raise ValueError(
            f"fit_white_gm: {x.size} samples give {len(curve)} block widths; "
            f"expected at least 4 (about 100 samples)"
        )
    n, N, s2 = (np.array(c, dtype=float) for c in zip(*curve, strict=True))
    if not np.all(s2 > 0):
        raise ValueError("fit_white_gm: the series does not vary (a block variance is 0)")
    top = x.size * dt_s
    taus = np.geomspace(0.05, top, 121) if taus_s is None else np.asarray(taus_s, float)
    k = N / (N - 1)
    sw = np.sqrt((N - 1) / 2)  # 1 / relative standard error of each s²
    a = k * (1 / n - 1 / (n * N))  # the white part's column (τ-free)
    best = None
    for tau in taus:
        phi = math.exp(-dt_s / tau)
        c = k * (gm_mean_factor(n, phi) - gm_mean_factor(n * N, phi))
        A = np.stack([a / s2 * sw, c / s2 * sw], axis=1)
        coef = _nnls2(A, sw)
        r = float(np.sum((A @ coef - sw) ** 2))
        if best is None or r < best[0]:
            best = (r, tau, coef, c)
    _, tau, (w, b), c = best
    rel = float(np.sqrt(np.mean(((w * a + b * c) / s2 - 1.0) ** 2)))
    return WhiteGM(
        white_var=float(w),
        slow_var=float(b),
        tau_s=float(tau),
        dt_s=dt_s,
        tau_resolved=bool(taus[0] < tau < taus[-1] and b > 0.01 * w),
        rel_rms=rel,
    )


def _nnls2(A: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares of two non-negative coefficients (the four cases, best kept)."""
    cands = []
    sol = np.linalg.lstsq(A, y, rcond=None)[0]
    if np.all(sol >= 0):
        cands.append(sol)
    for j in range(2):
        col = A[:, j]
        cj = max(0.0, float(col @ y / (col @ col)))
        cands.append(np.array([cj, 0.0]) if j == 0 else np.array([0.0, cj]))
    return min(cands, key=lambda c: float(np.sum((A @ c - y) ** 2)))


def tracker_accepted(x: np.ndarray, R: float, *, gate_nis: float = 25.0) -> np.ndarray:
    """The samples of an error series at rest that a tracker would accept: within
    ``√(gate_nis · R)`` (5σ of the declared variance ``R``, mm²) of the series' median, its
    prediction for a target at rest. What the fusion sees, and what is fitted."""
    x = np.asarray(x, dtype=float)
    return x[np.abs(x - np.median(x)) <= math.sqrt(gate_nis * R)]


def load_static_noise(folder: Path, sensor: str, *, depth_mm: float = 700.0) -> np.ndarray:
    """One sensor's static-target log as an error series about its mean (mm), scaled to
    ``depth_mm``: by ``(depth_mm / 860)²`` for the Xbox, whose structured-light depth error
    grows with the square of the depth (this scaling turns the log's 52.7 mm² into ≈ 23 mm²
    at 700 mm, the variance the simulator uses), unscaled for the time-of-flight v2.

    Raises
    ------
    ConfigError
        the file is missing or not a column of numbers (names the file).
    """
    x = read_column(Path(folder) / STATIC_LOGS[sensor], what=f"{sensor} static-target log")
    scale = (depth_mm / LOG_DEPTH_MM[sensor]) ** 2 if sensor == "xbox360" else 1.0
    return (x - x.mean()) * scale
