"""The linear closed loop of lqi mirrors its step law; the noise-free runs score like the bench."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench.control import CASES
from fusion_svc.bench.control_linear import (
    deterministic_case,
    fused_depth_filter,
    loop_matrices,
    loop_summary,
    lqi_from_config,
    r_eff_mm2,
)
from fusion_svc.bench.plants import make_plant
from fusion_svc.central.control.lqi import LQIController, LQIState
from fusion_svc.config import load_config

TS = 0.048


def _real_tick(ctl, plant, fuser, s):
    """One tick of the real controller (reference at its zero-flow depth: x_ref = 0, no
    feed-forward) and the plant, on the state layout of ``loop_matrices`` (mm, mA)."""
    b, d = ctl.base, ctl.delay
    xp, ub, xe, z = s[0:2], s[2:3], s[3:5], s[5]
    past, xf = s[6 : 6 + d], s[6 + d : 8 + d]
    yp = float(plant.C[0] @ xp)
    xm = fuser[0] @ xf
    xf1 = xm + fuser[1] * (yp - xm[0])
    state = LQIState(
        x_pred=xe / 1000.0,
        z_ms=z / 1000.0,
        u_prev_mA=0.0,
        x_ref=np.zeros(2),
        y_past=tuple(past / 1000.0),
    )
    out = ctl.step(state, b.y0_mm + float(xf1[0]), b.y0_mm)
    assert not out.clipped
    nxt = out.state
    xp1 = plant.A @ xp + 1000.0 * plant.B[:, 0] * ub[0]
    return np.concatenate(
        [
            xp1,
            [out.u_mA],
            1000.0 * nxt.x_pred,
            [1000.0 * nxt.z_ms],
            1000.0 * np.array(nxt.y_past),
            xf1,
        ]
    )


@pytest.mark.parametrize(
    ("integrate", "delay", "plant"),
    [("measured", 0, "gain_x3"), ("estimate", 0, "slow_x2"), ("measured", 2, "nominal")],
)
def test_the_linear_loop_is_the_controllers_own_step(integrate, delay, plant):
    ctl = LQIController(q_z_mm2s2=0.1, r_u_mA2=1.0, integrate=integrate, delay=delay)
    model = make_plant(plant).model
    fuser = fused_depth_filter(0.02, TS, r_eff_mm2(TS))
    loop = loop_matrices(ctl, model, fuser)
    rng = np.random.default_rng(1)
    for _ in range(3):
        s = 1e-3 * rng.standard_normal(loop.A.shape[0])
        np.testing.assert_allclose(loop.A @ s, _real_tick(ctl, model, fuser, s), atol=1e-9)


def test_the_fused_depth_filter_is_the_kalman_filters_limit():
    q, r = 30.0, r_eff_mm2(TS)
    F, L = fused_depth_filter(q, TS, r)
    Q = q * np.array([[TS**3 / 3, TS**2 / 2], [TS**2 / 2, TS]])
    P = np.eye(2) * 100.0
    for _ in range(5000):  # the covariance recursion, prediction then update
        P = F @ P @ F.T + Q
        K = P[:, 0] / (P[0, 0] + r)
        P = P - np.outer(K, P[0, :])
    np.testing.assert_allclose(L, K, rtol=1e-6)


def test_the_noise_rms_grows_with_the_measurement_noise():
    ctl = LQIController(q_z_mm2s2=0.1, r_u_mA2=1.0)
    loop = loop_matrices(ctl, make_plant("nominal").model, None)
    a, b = loop_summary(loop, TS, 1.0), loop_summary(loop, TS, 4.0)
    assert a["stable"] and a["slowest_s"] > 0
    assert b["noise_rms_true_mm"] == pytest.approx(2.0 * a["noise_rms_true_mm"], rel=2e-3)
    assert b["noise_rms_mA"] == pytest.approx(2.0 * a["noise_rms_mA"], rel=2e-3)


def test_a_noise_free_case_scores_like_the_bench():
    cfg = load_config(None)
    case = {c.name: c for c in CASES}["step10"]
    m = deterministic_case(cfg, case, lqi_from_config(cfg), None)
    assert m["stable"] and abs(m["ss_offset_mm"]) < 0.05
    assert m["settling_s"] is not None and m["peak_mA"] > cfg.central.op_current_mA


def test_slowest_mode_recovers_a_sampled_second_order_pole():
    from scipy.linalg import expm

    from fusion_svc.bench.control_linear import slowest_mode

    wn, zeta = 0.4, 0.3
    Ac = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    m = slowest_mode(expm(Ac * TS), TS)
    assert m["natural_rad_s"] == pytest.approx(wn, rel=1e-3)
    assert m["damping"] == pytest.approx(zeta, rel=1e-3)
    assert m["time_constant_s"] == pytest.approx(1 / (zeta * wn), rel=1e-3)
