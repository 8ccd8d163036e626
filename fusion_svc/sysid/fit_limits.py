"""How much of the closed-loop runs' depth a model driven by the current can explain at all.

A leave-one-run-out simulation fit (:func:`~.multifit.study`) is bounded by what the runs
allow. Per run, each figure an NRMSE fit (%, :func:`~.metrics.fit_percent`, scored on the
whole run as ``study`` scores ``fit_sim``):

``oe_in_sample``
    output error of each order in ``oe_orders``, fitted on that run alone, its offset from the
    whole run, simulated from rest (:func:`~.multirun.simulate_run`): the best simulation fit
    a linear model of that order reaches on a run it has *seen*. A model fitted on other runs
    scores lower on it, whatever its estimator.
``fir_in_sample``
    the least-squares FIR of ``fir_s`` seconds of the current (``fir_s / ts`` taps, the
    current before the run taken as its first value) plus an offset, on that run alone: the
    best fit of any linear model whose memory is ``fir_s`` (a FIR's least squares *is* its
    simulation error), in sample and with that many taps generous (it also fits noise).
``late_wander``
    ``1 − ‖y_late − mean(y_late)‖ / ‖y − mean(y)‖``, ``y_late`` the depth after ``late_s``:
    the fit of an oracle that reproduces the run exactly up to ``late_s`` and then holds the
    rest's mean. After the start-up step the current is the controller's echo of the depth
    (``sign_evidence``): the wander there is what the current reacts to, not what it causes,
    so a model of the current that got the start right and nothing else would score this.
    Meaningful only where the current is steady after ``late_s`` (``late_std_u_mA``); on a
    run whose current keeps moving it is no bound at all.
``noise_floor``
    ``1 − σ / std(y)``, σ the static-target camera logs' error averaged over ``noise_avg_s``
    and fused by inverse variance (the two cameras independent; the logs' 1/30 s spacing is an
    assumption, :mod:`.camera_noise`): the fit a perfect model would get if the recorded depth
    carried that much of the cameras' slow error. The recorded depth is the trackers'
    filtered output, whose sample-to-sample noise is far smaller (``hf_noise_mm``: the
    standard deviation of its second differences over √6, white-noise scaling); its slow
    error is what no model of the current can remove.

``best_in_sample`` is the largest of ``oe_in_sample`` and ``fir_in_sample`` for a run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigError
from .camera_noise import STATIC_LOGS, block_variance, load_static_noise
from .metrics import fit_percent
from .multirun import Run, fit_runs, simulate_run

__all__ = ["fir_fit", "camera_mean_std", "fit_limits"]

#: s, the assumed spacing of the static camera logs (data README: trackers at 15–30 Hz)
STATIC_LOG_TS = 1.0 / 30.0


def fir_fit(run: Run, taps: int) -> float:
    """In-sample NRMSE fit (%) of the least-squares FIR of ``taps`` taps plus an offset."""
    u, y = run.u, run.y
    if not 1 <= taps < y.size // 2:
        raise ConfigError(f"FIR: expected 1..{y.size // 2 - 1} taps for {run.name}, found {taps}")
    cols = [np.r_[np.full(i, u[0]), u[:-i]] for i in range(1, taps + 1)]
    phi = np.column_stack(cols + [np.ones(y.size)])
    theta, *_ = np.linalg.lstsq(phi, y, rcond=None)
    return fit_percent(y, phi @ theta)


def camera_mean_std(folder: Path, avg_s: float, *, depth_mm: float = 690.0) -> dict | None:
    """The static logs' error averaged over ``avg_s`` (s), per camera and fused (mm), or None
    when a log is absent or too short for 8 blocks of that width."""
    width = max(int(round(avg_s / STATIC_LOG_TS)), 1)
    var = {}
    for sensor, name in STATIC_LOGS.items():
        if not (folder / name).is_file():
            return None
        x = load_static_noise(folder, sensor, depth_mm=depth_mm)
        rows = [v for w, _, v in block_variance(x, (width,)) if w == width]
        if not rows or not rows[0] > 0:
            return None
        var[sensor] = rows[0]
    fused = 1.0 / sum(1.0 / v for v in var.values())
    return {
        "avg_s": avg_s,
        "width_samples": width,
        "std_mm": {k: math.sqrt(v) for k, v in var.items()},
        "fused_std_mm": math.sqrt(fused),
        "depth_mm": depth_mm,
    }


def _median(values: Sequence[float]) -> float | None:
    v = [x for x in values if math.isfinite(x)]
    return float(np.median(v)) if v else None


def fit_limits(
    runs: Sequence[Run],
    *,
    oe_orders: Sequence[int] = (2, 4),
    fir_s: float = 20.0,
    late_s: float = 30.0,
    static_logs: Path | None = None,
    noise_avg_s: float = 1.0,
) -> dict:
    """The figures of the module docstring, per run and their medians (a JSON-able dict)."""
    if not runs:
        raise ConfigError("fit limits: expected at least one run, found none")
    cam = None if static_logs is None else camera_mean_std(Path(static_logs), noise_avg_s)
    per_run = {}
    for run in runs:
        y = run.y
        oe = {}
        for n in oe_orders:
            m = fit_runs([run], n, structure="oe")
            ysim, _ = simulate_run(m, run, init_s=None)
            oe[str(n)] = fit_percent(y, ysim) if m.is_stable() else -math.inf
        taps = max(int(round(fir_s / run.ts)), 1)
        fir = fir_fit(run, taps)
        k = int(round(late_s / run.ts))
        late = y[k:]
        wander = 100.0 * (1.0 - np.linalg.norm(late - late.mean()) / np.linalg.norm(y - y.mean()))
        row = {
            "std_y_mm": float(y.std()),
            "late_std_y_mm": float(late.std()),
            "late_std_u_mA": float(run.u[k:].std()),
            "hf_noise_mm": float(np.diff(y, 2).std() / math.sqrt(6.0)),
            "oe_in_sample": oe,
            "fir_in_sample": fir,
            "best_in_sample": max([fir, *oe.values()]),
            "late_wander": float(wander),
        }
        if cam is not None:
            row["noise_floor"] = 100.0 * (1.0 - cam["fused_std_mm"] / float(y.std()))
        per_run[run.name] = row
    keys = ["best_in_sample", "fir_in_sample", "late_wander"] + (["noise_floor"] if cam else [])
    med = {k: _median([r[k] for r in per_run.values()]) for k in keys}
    for n in oe_orders:
        med[f"oe{n}_in_sample"] = _median([r["oe_in_sample"][str(n)] for r in per_run.values()])
    return {
        "settings": {
            "oe_orders": list(oe_orders),
            "fir_s": fir_s,
            "late_s": late_s,
            "noise_avg_s": noise_avg_s,
            "static_logs": None if static_logs is None else str(static_logs),
        },
        "camera": cam,
        "per_run": per_run,
        "median": med,
    }
