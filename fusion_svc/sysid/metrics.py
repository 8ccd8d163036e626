"""Goodness of fit: MSE, MATLAB's fit %, Akaike's final prediction error.

.. math::

    \\mathrm{MSE} = \\frac1N \\sum_k ε(k)^2, \\qquad
    \\mathrm{fit} = 100 \\left(1 - \\frac{\\lVert y - \\hat y\\rVert}
                                   {\\lVert y - \\bar y\\rVert}\\right)
    \\,\\%, \\qquad
    \\mathrm{FPE} = V \\frac{1 + d/N}{1 - d/N}

with ε the one-step prediction errors, V their mean square, d the number of estimated
parameters and N the number of samples. Fit is 100 % for a perfect prediction, 0 % for one no
better than the mean, and negative for worse.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..model import LinearModel
from .polymodel import PolyModel, predict, simulate

__all__ = ["mse", "fit_percent", "fpe", "Scores", "score", "motion_agreement"]


def mse(y: np.ndarray, yhat: np.ndarray) -> float:
    """Mean square of ``y − ŷ``, output units squared."""
    e = np.asarray(y, float) - np.asarray(yhat, float)
    return float(np.mean(e * e))


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """MATLAB's normalised-RMSE fit, 100·(1 − ‖y − ŷ‖/‖y − ȳ‖), %. ``-inf`` if ŷ is not finite."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    if not np.all(np.isfinite(yhat)):
        return float("-inf")
    den = np.linalg.norm(y - y.mean())
    if den == 0.0:
        raise ValueError("fit_percent: y is constant, the fit is undefined")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def fpe(v: float, d: int, n: int) -> float:
    """Akaike's final prediction error V (1 + d/N)/(1 − d/N); needs ``d < N``."""
    if not 0 <= d < n:
        raise ValueError(f"fpe: expected 0 <= d < N, found d={d}, N={n}")
    return float(v * (1.0 + d / n) / (1.0 - d / n))


@dataclass(frozen=True, slots=True)
class Scores:
    """One model on one data set. mse, fpe in output units²; fits in %."""

    mse: float
    fit_1step: float
    fit_sim: float
    fpe: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def score(
    model: PolyModel, u: np.ndarray, y: np.ndarray, *, skip: int | None = None
) -> tuple[Scores, np.ndarray, np.ndarray]:
    """Score ``model`` on (u, y); returns (scores, one-step prediction, simulation).

    The first ``skip`` samples (default: the model order) are left out of every measure, so
    the zero initial conditions of the predictor do not count.
    """
    skip = model.order if skip is None else skip
    yp = predict(model, u, y)
    with np.errstate(all="ignore"):
        ys = simulate(model, u, y)
    s = slice(skip, None)
    v = mse(y[s], yp[s])
    n = y.size - skip
    return (
        Scores(
            mse=v,
            fit_1step=fit_percent(y[s], yp[s]),
            fit_sim=fit_percent(y[s], ys[s]),
            fpe=fpe(v, model.n_params, n),
        ),
        yp,
        ys,
    )


def motion_agreement(
    model: LinearModel,
    u: np.ndarray,
    y_mm: np.ndarray,
    *,
    horizons: tuple[int, ...] = (5, 21, 42),
    start: int = 0,
) -> list[dict[str, float]]:
    """How well the model's response to the input predicts the *changes* of the output over
    short horizons: what a fusion that used the command would rely on.

    The model (deviation form, at rest with the first input) is driven with ``u − ū`` (mA);
    for each
    horizon ``H`` (samples), from sample ``start`` on, the predicted changes
    ``ŷ(k+H) − ŷ(k)`` (mm) are compared with the measured ``y(k+H) − y(k)``: their
    correlation and the ratio of their standard deviations (1 and 1 for a model that explains
    the motion; a model that explains nothing has correlation ~0). The model's input
    nonlinearity, if any, is not applied (the published model has none).

    Parameters
    ----------
    model : the linear model (``ts`` gives the horizons in seconds)
    u : (N,) input, mA
    y_mm : (N,) measured output, mm
    horizons : horizons in samples
    start : first sample judged (the model runs from sample 0)

    Returns
    -------
    One dict per horizon: ``horizon_s``, ``correlation``, ``std_ratio_model_vs_measured``.
    Raises ValueError on inputs of different lengths, a horizon or ``start`` that does not fit,
    a series that does not move, or a model with an input nonlinearity.
    """
    u = np.asarray(u, float)
    y = np.asarray(y_mm, float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(
            f"motion_agreement: u and y must be 1-D of one length, found {u.shape} and {y.shape}"
        )
    if not 0 <= start < u.size:
        raise ValueError(f"motion_agreement: start must be in 0..{u.size - 1}, found {start}")
    if model.input_nonlinearity is not None:
        raise ValueError(
            "motion_agreement: the model has an input nonlinearity; only a "
            "linear model is supported"
        )
    A, B, C = model.A, model.B[:, 0], model.C[0]
    v = u - u.mean()
    x = model.steady_state(float(v[0]))  # at rest with the first input: no start-up
    yhat = np.empty(u.size)
    for k in range(u.size):
        yhat[k] = 1000.0 * float(C @ x + model.D * v[k])
        x = A @ x + B * v[k]
    out = []
    for H in horizons:
        if not 0 < H < u.size - start - 2:
            raise ValueError(f"motion_agreement: horizon {H} does not fit {u.size - start} samples")
        dm, dy = yhat[start + H :] - yhat[start:-H], y[start + H :] - y[start:-H]
        if np.std(dm) == 0.0 or np.std(dy) == 0.0:
            raise ValueError(
                f"motion_agreement: over {H} samples the "
                f"{'model' if np.std(dm) == 0.0 else 'output'} does not move"
            )
        out.append(
            {
                "horizon_s": round(H * model.ts, 4),
                "correlation": float(np.corrcoef(dm, dy)[0, 1]),
                "std_ratio_model_vs_measured": float(np.std(dm) / np.std(dy)),
            }
        )
    return out
