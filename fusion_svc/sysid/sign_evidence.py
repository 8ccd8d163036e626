"""What the recorded closed-loop runs say about the sign of the plant's gain.

Per run (a :class:`~.multirun.Run` with its set-point and LQG estimate where recorded):

- ``start``: each run begins with the current at 0..60 mA for a few seconds and then raised
  by the controller to 160..178 mA within ~10 s; the depth's change from the first
  ``start_s`` seconds to the window ``[rise_from_s, rise_to_s]`` s against the current's change
  over the same windows: their ratio is a crude open-loop step gain, its sign the plant's
  (the current leads: it moved first, the depth followed over the next 10..20 s);
- ``steady``: after ``steady_from_s`` the current moves only by the controller's echo of the
  depth: the correlation of the two at lag 0 and the slope of current on depth (mA/mm); a
  negative slope means the controller as it ran *lowered* the current when the head was
  farther than the set-point, which is negative feedback only for a plant whose gain is
  positive; ``steady_u_std_mA``, ``steady_y_std_mm``: how much either moved there;
- ``setpoint_mm``, ``first_mm``, ``last_mm``: the set-point and where the head started and
  ended; ``yhat_minus_y_mm``: the mean of the LQG estimate minus the fused depth after
  ``steady_from_s`` (the estimate follows the depth in the same axis, mm from the camera).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .multirun import Run

__all__ = ["sign_evidence"]


def _window(run: Run, a_s: float, b_s: float) -> slice:
    return slice(int(round(a_s / run.ts)), int(round(b_s / run.ts)))


def sign_evidence(
    runs: Sequence[Run],
    *,
    start_s: float = 5.0,
    rise_from_s: float = 20.0,
    rise_to_s: float = 30.0,
    steady_from_s: float = 30.0,
) -> dict:
    """The per-run figures of the module docstring, and their medians (JSON-able)."""
    per = {}
    for r in runs:
        s0, s1 = _window(r, 0.0, start_s), _window(r, rise_from_s, rise_to_s)
        du = float(r.u[s1].mean() - r.u[s0].mean())
        dy = float(r.y[s1].mean() - r.y[s0].mean())
        st = _window(r, steady_from_s, r.u.size * r.ts)
        u, y = r.u[st] - r.u[st].mean(), r.y[st] - r.y[st].mean()
        row = {
            "start_du_mA": du,
            "start_dy_mm": dy,
            "start_gain_mm_per_mA": dy / du if du else None,
            "steady_corr_u_y": float(np.corrcoef(u, y)[0, 1]),
            "steady_du_dy_mA_per_mm": float(np.polyfit(y, u, 1)[0]),
            "steady_u_std_mA": float(u.std()),
            "steady_y_std_mm": float(y.std()),
            "first_mm": float(r.y[0]),
            "last_mm": float(r.y[-1]),
            "setpoint_mm": None if r.setpoint_mm is None else float(np.median(r.setpoint_mm)),
            "yhat_minus_y_mm": None
            if r.yhat_mm is None
            else float(np.mean(r.yhat_mm[st] - r.y[st])),
        }
        per[r.name] = row
    keys = ("start_gain_mm_per_mA", "steady_corr_u_y", "steady_du_dy_mA_per_mm")
    med = {k: float(np.median([p[k] for p in per.values() if p[k] is not None])) for k in keys}
    return {
        "windows_s": {
            "start": [0.0, start_s],
            "rise": [rise_from_s, rise_to_s],
            "steady_from": steady_from_s,
        },
        "runs": per,
        "median": med,
        "positive_start_gain_runs": sum(
            1 for p in per.values() if (p["start_gain_mm_per_mA"] or 0) > 0
        ),
    }
