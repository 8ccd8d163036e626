"""``bench fusion``'s ``recorded_noise``: a head at rest through recorded camera errors."""

from __future__ import annotations

import math

import numpy as np

from fusion_svc.bench.recorded_noise import recorded_noise_bench, recorded_noise_runs
from fusion_svc.bench.scoring import score_runs
from fusion_svc.central.fusion.adaptive import ImmParams
from fusion_svc.sysid.camera_noise import fit_white_gm, load_static_noise, tracker_accepted
from fusion_svc.sysid.data import write_column
from tests.conftest import shared_data


def _logs(folder, *, xbox_slow: float, n: int = 2000):
    """A stand-in of the static logs: v2 white; Xbox white plus a slow Gauss–Markov part."""
    rng = np.random.default_rng(7)
    phi = math.exp(-(1 / 30) / 2.0)
    b = np.zeros(n)
    for k in range(1, b.size):
        b[k] = phi * b[k - 1] + math.sqrt(xbox_slow * (1 - phi**2)) * rng.standard_normal()
    write_column(folder / "xbox_raw_face_depth_mm.csv", 860 + b + 4 * rng.standard_normal(n))
    write_column(folder / "v2_raw_face_depth_mm.csv", 651 + 3 * rng.standard_normal(1100))


def test_absent_logs_skip_the_section(tmp_path):
    assert recorded_noise_bench(tmp_path) is None


def test_runs_take_the_recorded_errors_in_order(tmp_path):
    _logs(tmp_path, xbox_slow=8.0)
    runs = recorded_noise_runs(tmp_path, "xbox_recorded", seed=1)
    assert len(runs) == 2  # two disjoint 1000-sample stretches of the Xbox log
    x = np.loadtxt(tmp_path / "xbox_raw_face_depth_mm.csv")
    err = (x - x.mean()) * (700 / 860) ** 2
    for r, (_, frames) in enumerate(runs):
        z = [f.z for f in frames if f.sensor == "xbox360"]
        np.testing.assert_allclose(np.array(z) - 700.0, err[1000 * r : 1000 * r + len(z)])


def test_section_reports_every_pairing_and_the_slow_model(tmp_path):
    _logs(tmp_path, xbox_slow=8.0, n=1000)  # one run per pairing
    doc = recorded_noise_bench(tmp_path, methods=("adaptive",), white_runs=1, fitted_runs=0)
    assert set(doc["pairings"]) == {"xbox_recorded", "v2_recorded", "both_recorded"}
    fit = doc["logs"]["xbox360"]["fit"]
    assert fit["tau_resolved"] and fit["slow_var_mm2"] > 1.0
    v2 = doc["logs"]["kinect_v2"]["fit"]
    assert v2["slow_var_mm2"] < 0.05 * v2["white_var_mm2"]
    row = doc["pairings"]["xbox_recorded"]
    assert row["runs"] == 1 and {"adaptive", "adaptive+"} <= set(row)
    # the slow Xbox error makes the white-noise filter too sure; its model makes it less so
    assert row["adaptive+"]["nees_above"] < row["adaptive"]["nees_above"]
    assert doc["white"]["runs"] == 1 and "disagreement_flags_per_min" in doc["white"]
    assert "disagreement_fitted" not in doc and "fusion_fitted" not in doc  # fitted_runs=0


def test_real_logs_show_the_white_noise_filter_too_sure():
    folder = shared_data("sensor_logs", "static")
    runs = recorded_noise_runs(folder, "both_recorded", seed=2015)
    fits = {
        s: fit_white_gm(tracker_accepted(load_static_noise(folder, s), R))
        for s, R in (("xbox360", 70.0), ("kinect_v2", 60.0))
    }
    slow = tuple((s, f.slow_var, f.tau_s) for s, f in fits.items())
    plain = score_runs("adaptive", runs)
    plus = score_runs("adaptive", runs, params=ImmParams(slow=slow))
    assert plain["nees_above"] > 0.1  # ≈ 22 % of the ticks too sure
    assert plus["nees_above"] < 0.02 and plus["nees_in_bounds"] > 0.9


def test_disagreement_on_fitted_noise_compares_the_tests():
    from fusion_svc.bench.recorded_noise import FITTED_TESTS, disagreement_on_fitted_noise
    from fusion_svc.sysid.camera_noise import WhiteGM

    fits = {
        "xbox360": WhiteGM(17.0, 6.0, 1.0, 1 / 30, True, 0.0),
        "kinect_v2": WhiteGM(8.0, 0.8, 2.3, 1 / 30, True, 0.0),
    }
    doc = disagreement_on_fitted_noise(fits, seed=3, runs=2, quiet_s=60.0, quiet_runs=1)
    assert set(doc["tests"]) == set(FITTED_TESTS) and doc["quiet_s"] == 60.0
    cusum, window = doc["tests"]["cusum+cross"], doc["tests"]["window 10 s / 4 mm"]
    for row in (cusum, window):
        assert {"xbox360", "kinect_v2", "false_episodes_per_min"} <= set(row)
    # the CUSUM takes the slow errors for a bias; the 10 s window does not, and is slow
    assert cusum["false_episodes"] > window["false_episodes"]
    assert window["xbox360"]["delay_median_s"] > 3.0


def test_fusion_on_fitted_noise_scores_default_and_testbed():
    from fusion_svc.bench.recorded_noise import fusion_on_fitted_noise
    from fusion_svc.sysid.camera_noise import WhiteGM

    fits = {
        "xbox360": WhiteGM(17.0, 6.0, 1.0, 1 / 30, True, 0.0),
        "kinect_v2": WhiteGM(8.0, 0.8, 2.3, 1 / 30, True, 0.0),
    }
    doc = fusion_on_fitted_noise(fits, seed=4, runs=1)
    assert doc["runs"] == 1
    assert set(doc) - {"runs"} == {"static", "raise", "step", "dropout", "bias"}
    for row in (v for k, v in doc.items() if k != "runs"):
        assert set(row) == {"centralized", "adaptive", "testbed"}
        assert {"rmse_mm", "nees_in_bounds", "nees_above", "max_step_mm"} <= set(row["testbed"])
    # at rest, slow errors make the white-noise filter too sure, the slow-error states not
    assert doc["static"]["testbed"]["nees_above"] < doc["static"]["adaptive"]["nees_above"]
