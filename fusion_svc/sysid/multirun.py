"""Identification from several runs at once, each with its own operating point.

Model (``n_a = n_b = n``, one sample of input delay; ``y`` in mm, ``u`` in mA; run ``r``)::

    v(k) = f(u(k))                                  (identity, or a dead band + saturation)
    y_r(k) = o_r + G(q) v_r(k) + H(q) e_r(k),      G = B/A,  H = C/A (armax) | 1 (oe) | 1/A (arx)

``o_r`` is run ``r``'s own offset: the depth its head would hold with no flow (each run was
set up by hand, so each has its own); G, H are common to all runs. Three estimators:

``arx``
    linear least squares of ``A y = B v + c_r + e`` over all runs (one intercept per run).
    Under feedback (the recorded current is the controller's output, which depends on past
    noise) and with coloured noise (the fused depth comes out of Kalman filters) it is
    biased: shown beside the others for that reason.
``armax``
    the prediction-error method with a noise model (direct approach): minimise
    ``Σ_r Σ_k ε_r(k)²``, ``ε_r = (A/C)(y_r − o_r) − (B/C) v_r``, over a, b, c and every
    ``o_r`` (:func:`scipy.optimize.least_squares`), started from ``arx``. With a noise model
    able to describe the real noise and a delay in the loop (the current acts one sample
    later), PEM is consistent in closed loop without knowing the controller (Ljung, *System
    Identification*, §13.4): the chosen method, because the runs' controller is not known
    exactly (the published LQG with an estimator initial value of 2100 mm and a valve that
    saturates), which rules out the indirect approach, and because each run's set-point is
    one constant, which rules out the set-point as an instrument (it does not move within a
    run).
``oe``
    output error, ``ε_r = y_r − o_r − (B/A) v_r``: minimises the simulation error itself
    (biased under feedback when the noise is not white; shown for comparison).

Every run's residuals start after ``burn`` samples (the filters' start transient). A run is
simulated (:func:`simulate_run`) from rest at its first current, its offset taken from its
first ``init_s`` seconds (or from the whole run), the rest pure simulation of the recorded
current; :func:`leave_one_out` fits on all other runs and simulates the one left out.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter, lfiltic

from ..errors import ConfigError
from ..model import DeadBandSaturation
from .metrics import fit_percent

__all__ = [
    "Run",
    "RunModel",
    "MULTI_STRUCTURES",
    "fit_runs",
    "simulate_run",
    "RunScore",
    "leave_one_out",
]

log = logging.getLogger(__name__)

#: the estimators :func:`fit_runs` knows
MULTI_STRUCTURES = ("arx", "armax", "oe")


@dataclass(frozen=True, slots=True)
class Run:
    """One experiment: ``u`` mA applied in period k, ``y`` mm measured at its start.

    ts : s;  setpoint_mm, yhat_mm : the closed-loop run's set-point and its LQG estimator's
    output (mm, row-aligned with ``y``), or None
    """

    name: str
    u: np.ndarray
    y: np.ndarray
    ts: float
    setpoint_mm: np.ndarray | None = field(default=None, repr=False)
    yhat_mm: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        u = np.asarray(self.u, dtype=float).ravel()
        y = np.asarray(self.y, dtype=float).ravel()
        if u.size != y.size:
            raise ConfigError(
                f"run {self.name}: expected as many input as output samples, found "
                f"{u.size} and {y.size}"
            )
        if u.size < 50:
            raise ConfigError(f"run {self.name}: expected at least 50 samples, found {u.size}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            raise ConfigError(f"run {self.name}: expected finite samples, found NaN or inf")
        if not self.ts > 0:
            raise ConfigError(f"run {self.name}: ts expected > 0 s, found {self.ts!r}")
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)


@dataclass(frozen=True, slots=True)
class RunModel:
    """A model common to several runs: ``A(q) (y − o_r) = B(q) f(u) + C(q) e``, y mm, u mA.

    a, b, c : polynomials in q⁻¹ (``a[0] = c[0] = 1``, ``b[0] = 0``; ``oe``: c = a)
    offsets_mm : per run name, ``o_r`` (mm, the no-flow depth of that run)
    nonlinearity : the input map f (None: identity)
    loss : mean squared residual, mm²
    """

    structure: str
    order: int
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    offsets_mm: dict[str, float]
    nonlinearity: DeadBandSaturation | None
    loss: float
    ts: float

    @property
    def dc_gain_mm_per_mA(self) -> float:
        """G(1) = B(1)/A(1), mm per mA of flow-equivalent current."""
        return float(np.sum(self.b) / np.sum(self.a))

    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    def is_stable(self) -> bool:
        return bool(np.all(np.abs(self.poles()) < 1.0))

    @property
    def time_constant_s(self) -> float:
        """``−Ts / ln|p|`` of the slowest pole, s (inf if unstable or on the circle)."""
        p = float(np.max(np.abs(self.poles())))
        return float("inf") if p >= 1.0 or p <= 0.0 else float(-self.ts / np.log(p))

    def input_of(self, u: np.ndarray) -> np.ndarray:
        """``v = f(u)``, mA."""
        return u if self.nonlinearity is None else self.nonlinearity.apply(u)

    def as_dict(self) -> dict:
        nl = self.nonlinearity
        return {
            "structure": self.structure,
            "order": self.order,
            "a": self.a.tolist(),
            "b": self.b.tolist(),
            "c": self.c.tolist(),
            "dc_gain_mm_per_mA": self.dc_gain_mm_per_mA,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles()],
            "time_constant_s": self.time_constant_s,
            "offsets_mm": self.offsets_mm,
            "nonlinearity": None
            if nl is None
            else {
                "dead_band_mA": nl.dead_band_mA,
                "saturation_mA": nl.saturation_mA,
                "jump": nl.jump,
            },
            "loss_mm2": self.loss,
        }


def _lag(x: np.ndarray, n: int) -> np.ndarray:
    """Columns x(k−1) … x(k−n) for k = n … N−1."""
    return np.column_stack([x[n - i : x.size - i] for i in range(1, n + 1)])


def _arx(runs: Sequence[Run], vs: list[np.ndarray], n: int, nb: int) -> tuple[np.ndarray, ...]:
    """Least squares with one intercept per run: θ = [a₁…a_n, b₁…b_nb, c_1…c_R]."""
    rows, target = [], []
    R = len(runs)
    for i, (run, v) in enumerate(zip(runs, vs, strict=True)):
        y = run.y
        onehot = np.zeros((y.size - n, R))
        onehot[:, i] = 1.0
        rows.append(np.hstack([-_lag(y, n), _lag(v, n)[:, :nb], onehot]))
        target.append(y[n:])
    phi, t = np.vstack(rows), np.concatenate(target)
    theta, *_ = np.linalg.lstsq(phi, t, rcond=None)
    e = t - phi @ theta
    a = np.r_[1.0, theta[:n]]
    b = np.r_[0.0, theta[n : n + nb]]
    offsets = theta[n + nb :] / np.sum(a)
    return a, b, offsets, float(np.mean(e * e))


def _stable_c(c: np.ndarray) -> np.ndarray:
    """C with its roots reflected into the unit circle (the predictor must be stable)."""
    r = np.roots(c)
    bad = np.abs(r) >= 1.0
    if not np.any(bad):
        return c
    r[bad] = 0.999 / np.conj(r[bad])
    return np.real(np.poly(r))


def _residuals(theta, runs, vs, n, nb, structure, burn):
    a = np.r_[1.0, theta[:n]]
    b = np.r_[0.0, theta[n : n + nb]]
    k = n + nb
    if structure == "armax":
        c = np.r_[1.0, theta[k : k + n]]
        k += n
    else:
        c = a
    out = []
    with np.errstate(all="ignore"):
        for i, (run, v) in enumerate(zip(runs, vs, strict=True)):
            d = run.y - theta[k + i]
            e = (
                lfilter(a, c, d) - lfilter(b, c, v)
                if structure == "armax"
                else d - lfilter(b, a, v)
            )
            out.append(e[burn:])
    e = np.concatenate(out)
    return e if np.all(np.isfinite(e)) else np.full(e.size, 1e6)


def fit_runs(
    runs: Sequence[Run],
    order: int,
    *,
    structure: str = "armax",
    nonlinearity: DeadBandSaturation | None = None,
    input_order: int | None = None,
    burn: int | None = None,
    max_nfev: int = 300,
) -> RunModel:
    """Estimate one model common to ``runs`` (module docstring), each run its own offset.

    Parameters
    ----------
    runs : at least one :class:`Run`, all with the same ``ts``
    order : n ≥ 1
    structure : one of :data:`MULTI_STRUCTURES`
    nonlinearity : the input map applied to every ``u`` first (None: linear)
    input_order : n_b, 1..order (default ``order``): ``n_b = 1`` has no finite zero, so the
        model's inverse is stable (what ``lqi``'s reference model needs)
    burn : residuals dropped at each run's start (default ``3·order``)
    """
    if structure not in MULTI_STRUCTURES:
        raise ConfigError(
            f"structure: expected one of {', '.join(MULTI_STRUCTURES)}, found {structure!r}"
        )
    if not runs:
        raise ConfigError("runs: expected at least one run, found none")
    if not (isinstance(order, (int, np.integer)) and 1 <= order <= 10):
        raise ConfigError(f"order: expected an integer 1..10, found {order!r}")
    ts = runs[0].ts
    if any(abs(r.ts - ts) > 1e-9 for r in runs):
        raise ConfigError(f"runs: expected one sample period, found {sorted({r.ts for r in runs})}")
    n = int(order)
    nb = n if input_order is None else int(input_order)
    if not 1 <= nb <= n:
        raise ConfigError(f"input_order: expected 1..{n}, found {input_order!r}")
    burn = 3 * n if burn is None else burn
    vs = [np.asarray(nonlinearity.apply(r.u) if nonlinearity else r.u, dtype=float) for r in runs]
    a, b, offsets, loss = _arx(runs, vs, n, nb)
    c = np.r_[1.0, np.zeros(n)]
    if structure != "arx":
        theta = np.r_[a[1:], b[1:], np.zeros(n) if structure == "armax" else [], offsets]
        res = least_squares(
            _residuals,
            theta,
            args=(runs, vs, n, nb, structure, burn),
            method="trf",
            x_scale="jac",
            max_nfev=max_nfev,
        )
        th = res.x
        a, b = np.r_[1.0, th[:n]], np.r_[0.0, th[n : n + nb]]
        k = n + nb
        if structure == "armax":
            c = _stable_c(np.r_[1.0, th[k : k + n]])
            k += n
        else:
            c = a.copy()
        offsets = th[k:]
        loss = float(np.mean(res.fun**2))
    return RunModel(
        structure=structure,
        order=n,
        a=a,
        b=b,
        c=c,
        offsets_mm={r.name: float(o) for r, o in zip(runs, offsets, strict=True)},
        nonlinearity=nonlinearity,
        loss=loss,
        ts=ts,
    )


def simulate_run(
    model: RunModel, run: Run, *, init_s: float | None = 5.0, offset_mm: float | None = None
) -> tuple[np.ndarray, int]:
    """Simulate ``y = o + G f(u)`` over ``run`` from rest; only its offset is fitted.

    The run is taken to start at rest (G's past inputs all ``f(u(0))``, its past outputs the
    steady state ``G(1) f(u(0))``); the offset ``o`` (the run's own operating point, unknown
    for a run left out) is the mean of ``y − G f(u)`` over the first ``init_s`` seconds
    (``m`` samples), or over the whole run with ``init_s`` None (``m`` = 0; MATLAB's
    ``compare`` with an estimated offset), or ``offset_mm`` (mm) when given: nothing of the
    run's output is used then (``m`` = 0). Returns ``(y_sim mm, m)``: score on ``y[m:]``.
    """
    v = np.asarray(model.input_of(run.u), dtype=float)
    n = model.order
    m = run.y.size if init_s is None else max(int(round(init_s / run.ts)), 1)
    if m >= run.y.size - 10 and init_s is not None:
        raise ConfigError(f"run {run.name}: init_s {init_s} s leaves too few samples to score")
    zi = lfiltic(model.b, model.a, [model.dc_gain_mm_per_mA * v[0]] * n, [v[0]] * n)
    s = lfilter(model.b, model.a, v, zi=zi)[0]
    if offset_mm is not None:
        return s + float(offset_mm), 0
    o = float(np.mean(run.y[:m] - s[:m]))
    return s + o, (0 if init_s is None else m)


@dataclass(frozen=True, slots=True)
class RunScore:
    """One run left out: the model fitted without it, and its simulation fit (%) on it."""

    run: str
    fit_sim: float
    model: RunModel = field(repr=False)

    def as_dict(self) -> dict:
        return {
            "run": self.run,
            "fit_sim_percent": self.fit_sim,
            "dc_gain_mm_per_mA": self.model.dc_gain_mm_per_mA,
            "time_constant_s": self.model.time_constant_s,
            "stable": self.model.is_stable(),
        }


def leave_one_out(
    runs: Sequence[Run],
    order: int,
    *,
    structure: str = "armax",
    nonlinearity: DeadBandSaturation | None = None,
    input_order: int | None = None,
    init_s: float | None = 5.0,
    progress: Callable[[str], None] | None = None,
) -> list[RunScore]:
    """Fit on all runs but one, simulate the one left out (:func:`simulate_run`); every run."""
    if len(runs) < 2:
        raise ConfigError(f"leave-one-run-out: expected at least 2 runs, found {len(runs)}")
    out = []
    for i, run in enumerate(runs):
        rest = [r for j, r in enumerate(runs) if j != i]
        model = fit_runs(
            rest, order, structure=structure, nonlinearity=nonlinearity, input_order=input_order
        )
        ysim, m = simulate_run(model, run, init_s=init_s)
        fit = fit_percent(run.y[m:], ysim[m:]) if model.is_stable() else float("-inf")
        out.append(RunScore(run.name, fit, model))
        if progress:
            progress(f"  {structure} n={order}: {run.name} left out: sim fit {fit:7.2f} %")
    return out
