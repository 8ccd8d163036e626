"""The metrics of a closed-loop run: settling, overshoot, steady state, stable, holds."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench import control_scoring as scoring
from fusion_svc.bench.closed_loop import Trace

TS = 0.048


def _trace(true_mm, *, ref_mm=690.0, u_mA=None, plant_mm=None, reason=None, hold=None):
    """A hand-made run at TS from t = 0."""
    true_mm = np.asarray(true_mm, dtype=float)
    n = true_mm.size
    return Trace(
        t=np.arange(n) * TS,
        true_mm=true_mm,
        plant_mm=true_mm if plant_mm is None else np.asarray(plant_mm, dtype=float),
        u_mA=np.full(n, 100.0) if u_mA is None else np.asarray(u_mA, dtype=float),
        ref_mm=np.full(n, ref_mm),
        est_mm=true_mm,
        mode=("track",) * n,
        reason=tuple(reason or [""] * n),
        beam_hold=np.zeros(n, dtype=bool) if hold is None else np.asarray(hold, dtype=bool),
        t_ref0=0.0,
        rest_mm=700.0,
        limits_mm=(662.0, 742.0),
        u_limits_mA=(190.0, 190.0),
    )


def test_settling_overshoot_and_steady_state_of_a_raise():
    n = int(40 / TS)
    t = np.arange(n) * TS
    # at rest until 10 s, then to 688 (2 mm past 690) by 12 s, back to 690 at 16 s
    true = np.interp(t, [0, 10, 12, 16, 40], [700, 700, 688, 690.2, 690.2])
    m = scoring.score_trace(_trace(true), t_move=10.0, direction=-1.0)
    assert set(m) == set(scoring.METRICS)
    assert m["overshoot_mm"] == pytest.approx(2.0, abs=0.01)
    # inside ±0.5 mm for good from where the return from 688 passes 689.5 (12 s + 1.5 mm at
    # 0.55 mm/s)
    assert m["settling_s"] == pytest.approx(2.0 + 1.5 / 0.55, abs=TS)
    assert m["ss_offset_mm"] == pytest.approx(0.2) and m["ss_rms_true_mm"] == pytest.approx(0.2)
    assert m["stable"] and m["peak_mA"] == 100.0 and m["max_du_mA_per_s"] == 0.0


def test_not_settled_and_the_stable_rule():
    n = int(40 / TS)
    far = scoring.score_trace(_trace(np.full(n, 696.0)), t_move=10.0, direction=-1.0)
    assert far["settling_s"] is None and not far["stable"]  # |error| 6 mm ≥ 5 mm
    assert far["overshoot_mm"] == 0.0
    pinned = scoring.score_trace(
        _trace(np.full(n, 690.0), u_mA=np.full(n, 190.0)), t_move=10.0, direction=-1.0
    )
    assert pinned["settling_s"] == 0.0 and not pinned["stable"]  # the current at its limit
    stop = np.full(n, 690.0)
    stop[5] = 662.0
    at_stop = scoring.score_trace(_trace(stop, plant_mm=stop), t_move=10.0, direction=-1.0)
    assert not at_stop["stable"]  # the plant reached its travel stop
    u = np.full(n, 100.0)
    u[300] = 110.0
    du = scoring.score_trace(_trace(np.full(n, 690.0), u_mA=u), t_move=10.0, direction=0.0)
    assert du["max_du_mA_per_s"] == pytest.approx(10.0 / TS) and du["overshoot_mm"] is None


def test_hold_latency_and_position_holds():
    n = 200
    t = np.arange(n) * TS
    true = np.where(t > 2.0, 703.0, 700.0)
    reason = ["position: out of tolerance" if 2.5 <= x < 4.0 else "" for x in t]
    hold = [bool(r) for r in reason]
    tr = _trace(true, ref_mm=700.0, reason=reason, hold=hold)
    k_cross = int(np.argmax(t > 2.0))
    k_hold = int(np.argmax(t >= 2.5))
    assert scoring.hold_latency_ms(tr, 2.0, 1.0) == pytest.approx(1000 * (t[k_hold] - t[k_cross]))
    assert scoring.position_holds(tr).sum() == sum(hold)
    other = _trace(true, ref_mm=700.0, reason=["cameras disagree"] * n, hold=[True] * n)
    assert scoring.hold_latency_ms(other, 2.0, 1.0) is None  # held, but not for position


def test_rising_edges_and_summarise():
    assert scoring.rising_edges(np.array([1, 1, 0, 1, 0, 0, 1], dtype=bool)) == 3
    assert scoring.rising_edges(np.zeros(5, dtype=bool)) == 0
    s = scoring.summarise(
        [
            {"settling_s": 3.0, "stable": True},
            {"settling_s": None, "stable": True},
            {"settling_s": 5.123456, "stable": False},
        ]
    )
    # None counts as the longest (not settled): the median of 3, 5.12, ∞ is 5.12
    assert s["settling_s"] == 5.1235 and s["stable"] is False
    assert s["per_seed"] == {"settling_s": [3.0, None, 5.1235], "stable": [True, True, False]}
    assert scoring.summarise([{"x": None}, {"x": None}, {"x": 1.0}])["x"] is None


def test_a_run_that_comes_into_the_band_just_before_its_end_is_not_settled():
    """Into ±0.5 mm for good only in its last seconds: not shown to stay (checked by removing
    the rule: settled 37 s after the move)."""
    n = int(50 / TS)
    t = np.arange(n) * TS
    late = np.interp(t, [0, 10, 12, 48, 50], [700, 700, 692, 690.6, 690.4])
    m = scoring.score_trace(_trace(late), t_move=10.0, direction=-1.0)
    assert m["settling_s"] is None
    # the same run, in the band SETTLE_STAY_S before its end: settled
    early = np.interp(t, [0, 10, 12, 40, 44, 50], [700, 700, 692, 690.6, 690.4, 690.4])
    m = scoring.score_trace(_trace(early), t_move=10.0, direction=-1.0)
    assert m["settling_s"] is not None and t[-1] - (10.0 + m["settling_s"]) >= 5.0
