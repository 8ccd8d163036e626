"""The disagreement part of `bench fusion`: flag rows, the tests side by side, the oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc.bench import disagreement as bench
from fusion_svc.bench.scenarios import Scenario, simulate_frames, static_truth
from fusion_svc.bench.track_chi2 import TrackChi2
from fusion_svc.central.gate.cusum import CusumDisagreement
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
    chi2 = bench.flag_times(sc, frames, TrackChi2())
    assert len(chi2) == len(rows) and not chi2[chi2[:, 0] < 10.0, 1].any()


def test_oracle_bound_is_monotone_and_matches_theory():
    o = bench.oracle_bound(
        22.7, seed=1, hs=(4.0, 10.0), levels_mm=(4.0, 5.0), runs=200, quiet_s=1200.0
    )
    lo, hi = o["cusum"]
    # a higher threshold: later flags, fewer false alarms
    assert lo["delay_median_s"] < hi["delay_median_s"]
    assert lo["false_per_min"] > hi["false_per_min"]
    # Siegmund: mean delay ≈ (h − 1 + e^−h) / I samples, I = δ²/(2R) = 0.55 per sample
    info = 25.0 / (2 * 22.7)
    assert hi["delay_median_s"] == pytest.approx((10.0 - 1 + math.exp(-10)) / info / 30.0, rel=0.2)
    w_lo, w_hi = o["window"]
    assert w_lo["within_0_5_s"] > w_hi["within_0_5_s"]
    # a 0.5 s mean at the bias level itself crosses it about half the time at 0.5 s
    assert 0.35 < w_hi["within_0_5_s"] < 0.75


def test_delays_of_no_scored_run_are_none():
    assert bench._delays([]) == {"delay_median_s": None, "delay_p90_s": None, "within_0_5_s": None}
    assert bench._delays([0.4, math.inf])["within_0_5_s"] == 0.5


def test_oracle_bound_on_slow_noise():
    """Part of the same variance made slow: the white-noise CUSUM false-alarms far more, and
    only a long window gets back to few false alarms, at a long delay."""
    kw = dict(seed=2, hs=(10.0,), levels_mm=(4.0,), runs=200, quiet_s=1200.0)
    white = bench.oracle_bound(22.7, **kw)
    slow = bench.oracle_bound(22.7, slow=(5.6, 1.3), window_s=(0.5, 10.0), after_s=30.0, **kw)
    assert slow["slow"] == {"var_mm2": 5.6, "tau_s": 1.3}
    assert slow["cusum"][0]["false_per_min"] > 20 * max(white["cusum"][0]["false_per_min"], 0.05)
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


class _Fixed:
    """A stand-in disagreement test: flags from ``at`` (s) on, naming ``suspect``."""

    name, label = "stand-in", "stand-in"
    a, b = sorted(SENSORS)

    def __init__(self, at: float, suspect: str | None) -> None:
        self.at, self.suspect = at, suspect

    def add(self, frame) -> None:
        pass

    def reset(self) -> None:
        pass

    def update(self, t: float):
        from fusion_svc.central.gate.base import Disagreement

        up = t >= self.at
        return Disagreement(0.0, 1.0, up, 0.0, 0.0, self.suspect if up else None)


def _bias_runs(sensor, seed):
    sc = Scenario("b", static_truth, duration_s=14.0, bias=(sensor, 10.0, 5.0))
    return {s: [(sc, simulate_frames(sc, seed=seed))] if s == sensor else [] for s in SENSORS}


def test_bias_outcome_of_central_as_shipped():
    out = bench.bias_outcome(_bias_runs("kinect_v2", 11))
    v2 = out["kinect_v2"]
    assert v2["ended_with"] == {"other": 1, "shifted": 0, "both": 0, "none": 0}
    assert v2["not_held"] == 0 and v2["up_at_onset"] == 0
    # the beam-on window is the flag's delay (< 2 s); in this run the fused depth strays
    # during it by less than the bias
    assert 0.0 < v2["beam_on_err_mm"]["max"] < 5.0 and v2["rest_err_mm"]["max"] < 3.0
    assert out["xbox360"]["ended_with"] == {"other": 0, "shifted": 0, "both": 0, "none": 0}
    assert out["xbox360"]["beam_on_err_mm"]["median"] is None


@pytest.mark.parametrize(
    "make, ended, not_held",
    [
        (lambda: _Fixed(10.0, "xbox360"), "shifted", 0),  # the wrong camera named at once
        (lambda: _Fixed(10.0, None), "both", 0),  # held, nobody named
        (lambda: _Fixed(math.inf, None), "both", 1),  # never held
    ],
    ids=["wrong-camera", "unnamed", "never"],
)
def test_bias_outcome_counts_what_the_fusion_was_left_with(make, ended, not_held):
    v2 = bench.bias_outcome(_bias_runs("kinect_v2", 12), make=make)["kinect_v2"]
    assert v2["ended_with"][ended] == 1 and sum(v2["ended_with"].values()) == 1
    assert v2["not_held"] == not_held
    if not_held:  # 4 s of a 5 mm v2 bias, the v2 fused at ~2/3 weight: well beyond the noise
        assert v2["beam_on_err_mm"]["max"] > 2.0 > v2["rest_err_mm"]["max"]
    else:  # held from the onset's tick: the beam was never on with the bias
        assert v2["beam_on_err_mm"]["max"] == 0.0 and v2["rest_err_mm"]["max"] is None


def test_bias_outcome_leaves_out_a_run_held_before_the_onset():
    v2 = bench.bias_outcome(_bias_runs("kinect_v2", 12), make=lambda: _Fixed(9.0, "xbox360"))[
        "kinect_v2"
    ]
    assert v2["up_at_onset"] == 1 and sum(v2["ended_with"].values()) == 0
    assert v2["beam_on_err_mm"]["median"] is None


class _Blip(_Fixed):
    """Flags from ``at`` until ``until`` (s), naming ``suspect``."""

    def __init__(self, at: float, until: float, suspect: str | None) -> None:
        super().__init__(at, suspect)
        self.until = until

    def update(self, t: float):
        r = super().update(t)
        return r if t < self.until else type(r)(0.0, 1.0, False, 0.0, 0.0, None)


@pytest.mark.parametrize(
    "suspect, held_s", [("xbox360", 5.5), (None, 0.5)], ids=["named", "unnamed"]
)
def test_the_beam_stays_held_while_a_named_camera_is_out(suspect, held_s):
    """A flag from 5 to 5.5 s: central holds the beam for it, and, when it named a camera,
    until the cameras have agreed for 5 s more."""
    sc = Scenario("s", static_truth, duration_s=20.0)
    frames = simulate_frames(sc, seed=5)
    rows = bench.flag_times(sc, frames, _Blip(5.0, 5.5, suspect))
    t, flag, held = rows[:, 0], rows[:, 1] > 0, rows[:, 3] > 0
    assert np.all(flag == ((t >= 5.0) & (t < 5.5)))
    t_agree = t[t >= 5.5][0]  # the first tick the cameras agree again
    out = (t >= t_agree) & (t < t_agree + 5.0) if suspect else np.zeros_like(flag)
    assert np.all(held == (flag | out))
    quiet = bench.score_test(
        lambda: _Blip(5.0, 5.5, suspect), {s: [] for s in SENSORS}, [(sc, frames)], []
    )
    assert quiet["false_episodes"] == 1
    assert quiet["false_hold_fraction"] == pytest.approx(held_s / 20.0, abs=0.01)


def test_bias_outcome_holds_for_a_camera_still_out_at_the_onset():
    # flagged 9-9.5 s naming the Xbox: out, and the beam held, until 14.5 s
    v2 = bench.bias_outcome(_bias_runs("kinect_v2", 12), make=lambda: _Blip(9.0, 9.5, "xbox360"))[
        "kinect_v2"
    ]
    assert v2["up_at_onset"] == 1 and sum(v2["ended_with"].values()) == 0


def test_bias_outcome_counts_a_beam_released_over_the_bias():
    v2 = bench.bias_outcome(_bias_runs("kinect_v2", 12), make=lambda: _Blip(10.5, 11.0, None))[
        "kinect_v2"
    ]
    assert v2["released"] == 1 and v2["not_held"] == 0 and v2["ended_with"]["both"] == 1
    assert v2["beam_on_err_mm"]["max"] > 0.0


def test_bias_outcome_scores_a_run_whose_false_hold_ended_before_the_onset():
    # unnamed, 5-5.5 s: the beam is on again long before the onset, so the run counts
    v2 = bench.bias_outcome(_bias_runs("kinect_v2", 12), make=lambda: _Blip(5.0, 5.5, None))[
        "kinect_v2"
    ]
    assert v2["up_at_onset"] == 0 and v2["not_held"] == 1
