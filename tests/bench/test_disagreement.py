"""The disagreement part of `bench fusion`: flag rows, the tests side by side, the oracle."""

from __future__ import annotations

import math

import pytest

from fusion_svc.bench import disagreement as bench
from fusion_svc.bench.scenarios import Scenario, simulate_frames, static_truth
from fusion_svc.central.disagreement import CusumDisagreement
from fusion_svc.config import SENSORS


@pytest.mark.parametrize("sensor", ["xbox360", "kinect_v2"])
def test_central_test_flags_and_names_a_biased_camera(sensor):
    sc = Scenario("b", static_truth, duration_s=13.0, bias=(sensor, 10.0, 5.0))
    rows = bench.flag_times(sc, simulate_frames(sc, seed=11), CusumDisagreement())
    assert not rows[rows[:, 0] < 10.0, 1].any()
    assert rows[rows[:, 0] > 12.0, 1].all()
    first = rows[rows[:, 1] > 0][0]
    assert 10.0 < first[0] < 12.0 and first[2] == SENSORS.index(sensor)


def test_difference_only_names_nobody_and_chi2_runs():
    sc = Scenario("b", static_truth, duration_s=14.0, bias=("xbox360", 10.0, 5.0))
    frames = simulate_frames(sc, seed=12)
    rows = bench.flag_times(sc, frames, CusumDisagreement(h_fast=0.0))
    assert rows[rows[:, 0] > 13.5, 1].all() and (rows[:, 2] == -1).all()
    chi2 = bench.flag_times(sc, frames, bench.TrackChi2())
    assert len(chi2) == len(rows) and not chi2[chi2[:, 0] < 10.0, 1].any()


def test_oracle_bound_is_monotone_and_matches_theory():
    o = bench.oracle_bound(22.7, seed=1, hs=(4.0, 10.0), levels_mm=(4.0, 5.0), runs=200,
                           quiet_s=1200.0)
    lo, hi = o["cusum"]
    # a higher threshold: later flags, fewer false alarms
    assert lo["delay_median_s"] < hi["delay_median_s"]
    assert lo["false_per_min"] > hi["false_per_min"]
    # Siegmund: mean delay ≈ (h − 1 + e^−h) / I samples, I = δ²/(2R) = 0.55 per sample
    I = 25.0 / (2 * 22.7)
    assert hi["delay_median_s"] == pytest.approx((10.0 - 1 + math.exp(-10)) / I / 30.0, rel=0.2)
    w_lo, w_hi = o["window"]
    assert w_lo["within_0_5_s"] > w_hi["within_0_5_s"]
    # a 0.5 s mean at the bias level itself crosses it about half the time at 0.5 s
    assert 0.35 < w_hi["within_0_5_s"] < 0.75


def test_delays_of_no_scored_run_are_none():
    assert bench._delays([]) == {"delay_median_s": None, "delay_p90_s": None,
                                 "within_0_5_s": None}
    assert bench._delays([0.4, math.inf])["within_0_5_s"] == 0.5


def test_oracle_bound_on_slow_noise():
    """Part of the same variance made slow: the white-noise CUSUM false-alarms far more, and
    only a long window gets back to few false alarms, at a long delay."""
    kw = dict(seed=2, hs=(10.0,), levels_mm=(4.0,), runs=200, quiet_s=1200.0)
    white = bench.oracle_bound(22.7, **kw)
    slow = bench.oracle_bound(22.7, slow=(5.6, 1.3), window_s=(0.5, 10.0), after_s=30.0, **kw)
    assert slow["slow"] == {"var_mm2": 5.6, "tau_s": 1.3}
    assert slow["cusum"][0]["false_per_min"] > 20 * max(white["cusum"][0]["false_per_min"],
                                                        0.05)
    short, long_ = slow["window"]
    assert short["window_s"] == 0.5 and long_["window_s"] == 10.0
    assert long_["false_per_min"] < 0.2 * short["false_per_min"]
    assert long_["delay_median_s"] > 5.0
    with pytest.raises(ValueError, match="expected slow"):
        bench.oracle_bound(22.7, seed=1, slow=(30.0, 1.0))
    as_list = bench.oracle_bound(22.7, slow=(5.6, 1.3), window_s=[0.5, 10.0], after_s=30.0, **kw)
    assert as_list["window"] == slow["window"]


def test_missed_runs_count_as_infinitely_late():
    d = bench._delays([0.3] * 8 + [math.inf] * 2)
    assert d["delay_p90_s"] == math.inf and d["delay_median_s"] == 0.3
    assert d["within_0_5_s"] == 0.8


def test_more_runs_than_the_seeds_keep_apart_are_refused():
    with pytest.raises(ValueError, match="expected 1..500 bias runs .* found 501 and 4"):
        bench.disagreement_stats(seed=1, runs=501)
