"""The white + Gauss–Markov error model of a camera's static-target log."""

import math

import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.camera_noise import (
    block_variance,
    fit_white_gm,
    gm_mean_factor,
    load_static_noise,
    tracker_accepted,
)
from tests.conftest import shared_data


def _gm(n: int, var: float, tau_s: float, dt: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    phi = math.exp(-dt / tau_s)
    b = np.empty(n)
    b[0] = math.sqrt(var) * rng.standard_normal()
    w = math.sqrt(var * (1 - phi * phi)) * rng.standard_normal(n)
    for k in range(1, n):
        b[k] = phi * b[k - 1] + w[k]
    return b


def test_gm_mean_factor_against_the_sum_of_correlations():
    phi, m = 0.9, 7
    direct = sum(phi ** abs(i - j) for i in range(m) for j in range(m)) / m**2
    assert gm_mean_factor(m, phi) == pytest.approx(direct, rel=1e-12)
    assert gm_mean_factor(m, 0.0) == pytest.approx(1 / m)


def test_block_variance_of_white_noise_falls_as_one_over_n():
    x = 3.0 * np.random.default_rng(0).standard_normal(60000)
    curve = {n: v for n, _, v in block_variance(x)}
    for n in (1, 10, 100):  # 600 blocks at n = 100: a relative standard error of 6 %
        assert curve[n] == pytest.approx(9.0 / n, rel=0.2)
    assert max(curve) == 300 and all(N >= 8 for _, N, _ in block_variance(x))


def test_fit_recovers_white_plus_gauss_markov():
    dt = 1 / 30
    x = _gm(30000, 10.0, 2.0, dt, 1) + math.sqrt(30.0) * np.random.default_rng(2).standard_normal(
        30000
    )
    fit = fit_white_gm(x, dt_s=dt)
    assert fit.white_var == pytest.approx(30.0, rel=0.1)
    assert fit.slow_var == pytest.approx(10.0, rel=0.3)
    assert 1.2 < fit.tau_s < 3.5 and fit.tau_resolved
    assert fit.mean_var(1) == pytest.approx(np.var(x), rel=0.1)


def test_fit_of_white_noise_finds_no_slow_part():
    fit = fit_white_gm(2.0 * np.random.default_rng(3).standard_normal(5000))
    assert fit.slow_var < 0.02 * fit.white_var and not fit.tau_resolved
    assert fit.white_var == pytest.approx(4.0, rel=0.1)


def test_a_drift_over_the_log_is_not_resolved():
    # 3 mm over the log: a process slower than the log, which cannot tell it from a drift
    x = np.linspace(-1.5, 1.5, 1000) + np.random.default_rng(5).standard_normal(1000)
    fit = fit_white_gm(x)
    assert not fit.tau_resolved and fit.tau_s == pytest.approx(1000 / 30)
    assert fit.slow_var > 0.3


@pytest.mark.parametrize(
    "x,match",
    [
        (np.random.default_rng(6).standard_normal(30), "expected at least 4"),
        (np.ones(500), "does not vary"),
        (np.array([1.0, np.nan] * 100), "finite"),
    ],
    ids=["short", "constant", "nan"],
)
def test_bad_series_is_refused(x, match):
    with pytest.raises(ValueError, match=match):
        fit_white_gm(x)


def test_missing_log_names_the_file(tmp_path):
    with pytest.raises(ConfigError, match="xbox360 static-target log.*not found"):
        load_static_noise(tmp_path, "xbox360")


def test_real_logs_are_not_white():
    folder = shared_data("sensor_logs", "static")
    xb, v2 = (load_static_noise(folder, s) for s in ("xbox360", "kinect_v2"))
    # scaled to 700 mm, the Xbox log has the variance the simulator uses (22.7 mm²)
    assert np.var(xb) == pytest.approx(22.7, rel=0.05)
    assert np.var(v2) == pytest.approx(11.5, rel=0.05)
    for x in (xb, v2):  # means of 1 s (30 samples) vary far more than white noise allows
        v30 = {n: v for n, _, v in block_variance(x)}[30]
        assert v30 > 2.0 * np.var(x) / 30
    fx = fit_white_gm(xb)
    assert fx.tau_resolved and 0.5 < fx.tau_s < 5 and 3 < fx.slow_var < 9
    # the trackers' gate (5σ of R = 60 mm²) takes one v2 sample out: a quarter of its variance
    v2g = tracker_accepted(v2, 60.0)
    assert v2.size - v2g.size == 1 and np.var(v2g) < 0.8 * np.var(v2)
    assert tracker_accepted(xb, 70.0).size == xb.size


def test_testbed_config_holds_the_fitted_slow_errors():
    from pathlib import Path

    from fusion_svc.config import load_config

    folder = shared_data("sensor_logs", "static")
    c = load_config(Path(__file__).resolve().parents[2] / "config" / "testbed.toml").central
    for s, R in (("xbox360", 70.0), ("kinect_v2", 60.0)):  # the trackers' declared R
        fit = fit_white_gm(tracker_accepted(load_static_noise(folder, s), R))
        assert c.fusion_slow_var_mm2[s] == pytest.approx(fit.slow_var, abs=0.01)
        assert c.fusion_slow_tau_s[s] == pytest.approx(fit.tau_s, abs=0.01)
