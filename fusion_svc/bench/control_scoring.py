"""The metrics of a closed-loop run (:class:`~fusion_svc.bench.closed_loop.Trace`).

All against the *true* depth (the plant's, plus the head's own move), which no controller
sees. ``t_move`` is the set-point change (or the head's own move), in the run's clock; the
final set-point is the last tick's.

- ``settling_s``: from ``t_move`` until the true depth enters ±``SETTLE_BAND_MM`` of the final
  set-point and stays there to the end, for at least ``SETTLE_STAY_S``; None when it is
  outside at the end or entered later than that before the end (a run that comes into the
  band in its last seconds has not shown that it stays: the published LQG on a plant twice
  as slow entered 2 s before the end and left 1.6 mm off on average over the last 10 s);
- ``overshoot_mm``: how far the true depth goes past the final set-point in the direction of
  the move (``direction``: −1 toward the camera, +1 away; 0: None);
- ``ss_rms_true_mm``, ``ss_offset_mm``: rms and mean of true depth − set-point over the last
  ``LAST_S`` s;
- ``peak_mA``: largest |valve current| commanded (after the valve mapping);
  ``max_du_mA_per_s``: largest |Δu| / Ts between consecutive ticks;
- ``beam_hold_fraction``: share of the ticks with the beam held;
- ``stable``: the plant's depth never reaches a travel stop, the current is not pinned at a
  driver limit over the whole of the last ``LAST_S`` s, and |true depth − set-point| <
  ``STABLE_ERROR_MM`` throughout the last ``LAST_S`` s.

Position hold: :func:`hold_latency_ms` (the true error out of tolerance → the beam held for
``position``) and :func:`rising_edges` of :func:`position_holds` (false holds at rest).
:func:`summarise` gives the medians over runs (None counted as the longest: not settled, never
held; booleans: all) and the per-run lists.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .closed_loop import Trace

__all__ = [
    "rounded",
    "SETTLE_BAND_MM",
    "SETTLE_STAY_S",
    "LAST_S",
    "STABLE_ERROR_MM",
    "METRICS",
    "score_trace",
    "position_holds",
    "rising_edges",
    "hold_latency_ms",
    "summarise",
]

#: ± mm around the final set-point that counts as settled
SETTLE_BAND_MM = 0.5
#: s, how long a run must stay in that band before its end to count as settled
SETTLE_STAY_S = 5.0
#: s, the steady-state window at the end of a run
LAST_S = 10.0
#: mm, the largest error in the steady-state window of a stable run
STABLE_ERROR_MM = 5.0
#: the keys of :func:`score_trace`
METRICS = (
    "settling_s",
    "overshoot_mm",
    "ss_rms_true_mm",
    "ss_offset_mm",
    "peak_mA",
    "max_du_mA_per_s",
    "beam_hold_fraction",
    "stable",
)
_EPS_S = 1e-9


def score_trace(tr: Trace, *, t_move: float, direction: float) -> dict[str, Any]:
    """The metrics of the module docstring for one run (``t_move`` s, ``direction`` ±1 or 0)."""
    ts = float(tr.t[1] - tr.t[0]) if tr.t.size > 1 else 0.0
    final = float(tr.ref_mm[-1])
    after = tr.t >= t_move - _EPS_S
    err = tr.true_mm[after] - final
    outside = np.flatnonzero(np.abs(err) > SETTLE_BAND_MM)
    if outside.size == 0:
        settling: float | None = 0.0
    elif outside[-1] == err.size - 1:
        settling = None
    else:
        settling = float(tr.t[after][outside[-1] + 1] - t_move)
        if tr.t[-1] - (t_move + settling) < SETTLE_STAY_S - _EPS_S:
            settling = None  # came in too late to show that it stays
    last = tr.t >= tr.t[-1] - LAST_S + _EPS_S
    e_last = tr.true_mm[last] - tr.ref_mm[last]
    lo, hi = tr.limits_mm
    u_out, u_in = tr.u_limits_mA
    pinned = bool(np.all((tr.u_mA[last] >= u_in - 1e-6) | (tr.u_mA[last] <= -u_out + 1e-6)))
    at_stop = bool(np.any((tr.plant_mm <= lo + 1e-6) | (tr.plant_mm >= hi - 1e-6)))
    return {
        "settling_s": settling,
        "overshoot_mm": None if not direction else max(0.0, float(np.max(direction * err))),
        "ss_rms_true_mm": float(np.sqrt(np.mean(e_last**2))),
        "ss_offset_mm": float(np.mean(e_last)),
        "peak_mA": float(np.max(np.abs(tr.u_mA))),
        "max_du_mA_per_s": float(np.max(np.abs(np.diff(tr.u_mA)))) / ts if ts else 0.0,
        "beam_hold_fraction": float(np.mean(tr.beam_hold)),
        "stable": not (at_stop or pinned or float(np.max(np.abs(e_last))) >= STABLE_ERROR_MM),
    }


def position_holds(tr: Trace) -> np.ndarray:
    """Per tick: the beam held for ``position`` (the reason names it)."""
    return tr.beam_hold & np.array(["position" in r for r in tr.reason], dtype=bool)


def rising_edges(flags: np.ndarray) -> int:
    """How many times ``flags`` goes up (a run that starts up counts once)."""
    f = np.asarray(flags, dtype=bool)
    return int(np.count_nonzero(f[1:] & ~f[:-1])) + int(f.size > 0 and f[0])


def hold_latency_ms(tr: Trace, t_move: float, tolerance_mm: float) -> float | None:
    """ms from the first tick at or after ``t_move`` (s) with |true − set-point| >
    ``tolerance_mm`` to the first tick from then on with the beam held for ``position``;
    None when either never comes."""
    out = (tr.t >= t_move - _EPS_S) & (np.abs(tr.true_mm - tr.ref_mm) > tolerance_mm)
    if not out.any():
        return None
    k = int(np.argmax(out))
    held = position_holds(tr)[k:]
    if not held.any():
        return None
    return 1000.0 * float(tr.t[k + int(np.argmax(held))] - tr.t[k])


def _median(values: list[Any]) -> Any:
    if all(isinstance(v, bool) for v in values):
        return all(values)
    m = float(np.median([math.inf if v is None else v for v in values]))
    return None if math.isinf(m) else m


def rounded(v: Any) -> Any:
    return round(v, 4) if isinstance(v, float) else v


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """``{metric: median, ..., "per_seed": {metric: [per run]}}`` of runs with the same keys
    (medians: module docstring; floats rounded to 4 decimals)."""
    keys = list(runs[0])
    out: dict[str, Any] = {k: rounded(_median([r[k] for r in runs])) for k in keys}
    out["per_seed"] = {k: [rounded(r[k]) for r in runs] for k in keys}
    return out
