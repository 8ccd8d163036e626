import numpy as np
import pytest

from fusion_svc.report import compute_metrics, series_from_records
from fusion_svc.report_plot import plot_report


def _records(noise_fused=0.3, settle_after=5.0):
    rng = np.random.default_rng(1)
    recs = []
    ts = np.arange(0.0, 60.0, 0.048)
    for t in ts:  # truth: 700 until 20 s, then a first-order move to 690 (tau 1 s), back at 40
        if t < 20:
            d = 700.0
        elif t < 40:
            d = 690.0 + 10.0 * np.exp(-(t - 20.0) / 1.0)
        else:
            d = 700.0 - 10.0 * np.exp(-(t - 40.0) / 1.0)
        recs.append(
            {
                "pipe": "world",
                "t_rx": t,
                "frame": {"t": t, "depth_mm": d, "inlet_mA": 100.0, "outlet_mA": 0.0},
            }
        )
        ref = 690.0 if 20 <= t < 40 else 700.0
        recs.append(
            {
                "pipe": "command",
                "t_rx": t,
                "frame": {
                    "t_send": t,
                    "t_capture": t - 0.03,
                    "u_mA": 100.0,
                    "ref_mm": ref,
                    "est_mm": d + rng.normal(0, noise_fused),
                    "mode": "track",
                    "beam_hold": t < 1.0,
                },
            }
        )
    for sensor, sd in (("xbox360", 2.0), ("kinect_v2", 1.5)):
        for i, t in enumerate(np.arange(0.0, 60.0, 1 / 30)):
            d = np.interp(t, ts, [r["frame"]["depth_mm"] for r in recs if r["pipe"] == "world"])
            recs.append(
                {
                    "pipe": f"track.{sensor}",
                    "t_rx": t,
                    "frame": {
                        "t_capture": t,
                        "x": [d + rng.normal(0, sd), 0.0],
                        "z": None,
                        "face": None if i % 20 == 0 else [1, 2, 3, 4],
                        "state": "warming_up" if t < 1 else "tracking",
                    },
                }
            )
    return recs


def test_metrics_on_known_signals():
    m = compute_metrics(series_from_records(_records()))
    assert m["fps"]["xbox360"] == pytest.approx(30.0, rel=1e-3)
    assert m["detect_rate"]["kinect_v2"] == pytest.approx(0.95, abs=0.001)
    assert m["rmse_mm"]["xbox360"] == pytest.approx(2.0, rel=0.1)
    assert m["rmse_mm"]["kinect_v2"] == pytest.approx(1.5, rel=0.1)
    assert m["rmse_mm"]["fused"] == pytest.approx(0.3, rel=0.1)
    assert m["fused_std_static_mm"] == pytest.approx(0.3, rel=0.15)
    # 10 mm exponential with tau 1 s enters the ±1 mm band at ln(10) s
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.05)
    assert m["overshoot_mm"] == 0.0
    assert m["steady_state_rms_mm"] == pytest.approx(0.0, abs=0.01)
    assert m["beam_hold_fraction"] == pytest.approx(1.0 / 60.0, abs=0.002)


def test_never_settling_is_null_not_a_number():
    recs = [r for r in _records() if r["pipe"] != "world"]
    for t in np.arange(0, 60, 0.048):  # truth never moves
        recs.append(
            {
                "pipe": "world",
                "t_rx": t,
                "frame": {"t": t, "depth_mm": 700.0, "inlet_mA": 0.0, "outlet_mA": 0.0},
            }
        )
    m = compute_metrics(series_from_records(recs))
    assert m["settling_time_s"] is None
    assert m["steady_state_rms_mm"] == pytest.approx(10.0, abs=0.01)


def test_plot_written(tmp_path):
    p = tmp_path / "r.png"
    plot_report(series_from_records(_records()), str(p))
    assert p.stat().st_size > 10_000


def test_hold_before_the_first_estimate_is_no_reference_step():
    recs = _records()
    early = [
        {
            "pipe": "command",
            "t_rx": -1.0 + 0.048 * k,
            "frame": {
                "t_send": -1.0 + 0.048 * k,
                "t_capture": -1.0 + 0.048 * k,
                "u_mA": 0.0,
                "ref_mm": 0.0,
                "est_mm": 0.0,
                "mode": "hold",
                "beam_hold": True,
            },
        }
        for k in range(20)
    ]
    m = compute_metrics(series_from_records(early + recs))
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.05)
    assert m["fused_std_static_mm"] == pytest.approx(0.3, rel=0.15)


def test_no_world_samples_gives_null_accuracy_and_control_from_the_fused_estimate():
    # a real-testbed recording: no truth, so no accuracy figures; the control figures judge
    # central's fused estimate instead, and say so
    recs = [r for r in _records(noise_fused=0.05) if r["pipe"] != "world"]
    m = compute_metrics(series_from_records(recs))
    assert m["rmse_mm"] == {"xbox360": None, "kinect_v2": None, "fused": None}
    assert m["control_depth"] == "fused"
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.1)
    assert m["fused_std_static_mm"] == pytest.approx(0.05, rel=0.2)
    assert compute_metrics(series_from_records(_records()))["control_depth"] == "truth"


def test_bad_world_samples_are_skipped_not_a_crash():
    good = _records()
    bad = [
        {"pipe": "world", "t_rx": 1.0, "frame": f}
        for f in (
            {"t": 1.0},
            {"t": float("nan"), "depth_mm": 700.0},
            {"t": 2.0, "depth_mm": "x"},
            None,
        )
    ]
    s = series_from_records(good + bad)
    ref = series_from_records(good)
    assert np.array_equal(s.truth_t, ref.truth_t) and np.array_equal(s.truth_mm, ref.truth_mm)
    assert compute_metrics(s) == compute_metrics(ref)
