"""Adaptive (IMM) fusion: the IMM steps by hand, estimated noise, late frames, disagreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc import motion
from fusion_svc.central.fusion import make_fuser
from fusion_svc.central.fusion.adaptive import (
    AdaptiveFuser,
    ImmParams,
    ImmState,
    imm_combine,
    imm_predict,
    imm_update,
)
from fusion_svc.central.fusion.centralized import kf_update
from fusion_svc.central.fusion.noise import cwna_noise

BOTH = ("xbox360", "kinect_v2")
P_ = ImmParams(q_quiet=0.1, q_move=10.0, tau_quiet=10.0, tau_move=1.0)


def test_imm_predict_and_update_by_hand():
    s = ImmState(0.0, ((700.0, 1.0, 4.0, 0.0, 1.0), (702.0, 3.0, 4.0, 0.0, 1.0)), (0.8, 0.2))
    p = imm_predict(s, 0.5, P_)
    a, b = -math.expm1(-0.05), -math.expm1(-0.5)  # switch probabilities
    c = (0.8 * (1 - a) + 0.2 * b, 0.8 * a + 0.2 * (1 - b))
    assert p.mu == pytest.approx(c)
    w = np.array([0.8 * (1 - a), 0.2 * b]) / c[0]  # μ_{i|quiet}
    x0 = w @ np.array([[700.0, 1.0], [702.0, 3.0]])
    dx = np.array([[700.0, 1.0], [702.0, 3.0]]) - x0
    P0 = sum(w[i] * (np.diag([4.0, 1.0]) + np.outer(dx[i], dx[i])) for i in range(2))
    F = motion.transition(0.5)
    d, v, pa, pb, pc = p.models[0]
    np.testing.assert_allclose([d, v], F @ x0)
    np.testing.assert_allclose([[pa, pb], [pb, pc]], F @ P0 @ F.T + cwna_noise(0.5, 0.1))
    u = imm_update(p, 701.0, 20.0)
    for j in range(2):  # each model: a plain KF update
        d, v, pa, pb, pc = p.models[j]
        x, P = kf_update(np.array([d, v]), np.array([[pa, pb], [pb, pc]]), 701.0, 20.0)
        np.testing.assert_allclose(u.models[j][:2], x)
        np.testing.assert_allclose(
            [u.models[j][2], u.models[j][3], u.models[j][4]], [P[0, 0], P[0, 1], P[1, 1]]
        )
    L = [
        math.exp(-0.5 * (701.0 - m[0]) ** 2 / (m[2] + 20)) / math.sqrt(m[2] + 20) for m in p.models
    ]
    mu = np.array(p.mu) * L
    assert u.mu == pytest.approx(tuple(mu / mu.sum()))


def test_combine_holds_the_spread_of_the_models():
    s = ImmState(0.0, ((700.0, 0.0, 1.0, 0.0, 1.0), (704.0, 0.0, 1.0, 0.0, 1.0)), (0.5, 0.5))
    x, P = imm_combine(s)
    np.testing.assert_allclose(x, [702.0, 0.0])
    np.testing.assert_allclose(P, [[1.0 + 4.0, 0.0], [0.0, 1.0]])


def test_params_are_checked():
    with pytest.raises(ValueError, match="q_quiet"):
        ImmParams(q_quiet=5.0, q_move=1.0)
    with pytest.raises(ValueError, match="tau_move"):
        ImmParams(tau_move=0.0)


def _static_pair(track, n, *, bias=0.0, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 100.0 + k / 30
        for s, sd, R in (("xbox360", 4.76, 70.0), ("kinect_v2", 3.39, 60.0)):
            z = 700.0 + sd * rng.standard_normal() + (bias if s == "xbox360" else 0.0)
            out.append(
                track(
                    s,
                    t + (0.01 if s == "kinect_v2" else 0.0),
                    (z, 0.0),
                    ((6.4, 10.9), (10.9, 38.1)),
                    z=z,
                    R=R,
                    K=(0.107, 0.182),
                    seq=k,
                )
            )
    return out


def test_adaptive_is_registered_and_late_frames_land_in_order(track):
    frames = _static_pair(track, 12)
    f1, f2 = (
        make_fuser("adaptive", sigma_a2=2000.0, params=P_),
        AdaptiveFuser(sigma_a2=2000.0, params=P_),
    )
    for fr in frames:
        f1.add(fr)
    swapped = frames[:-4] + [frames[-3], frames[-4], frames[-1], frames[-2]]
    for fr in swapped:
        f2.add(fr)
    e1, e2 = f1.estimate(100.5, BOTH), f2.estimate(100.5, BOTH)
    np.testing.assert_allclose(e2.x, e1.x)
    np.testing.assert_allclose(e2.P, e1.P)
    assert f1.estimate(100.5, ["kinect_v2"]).sensors == ("kinect_v2",)


def test_a_lasting_camera_bias_enters_the_fused_variance(track):
    quiet, biased = AdaptiveFuser(sigma_a2=2000.0), AdaptiveFuser(sigma_a2=2000.0)
    for fr in _static_pair(track, 150):
        quiet.add(fr)
    for fr in _static_pair(track, 150, bias=8.0):
        biased.add(fr)
    t = 100.0 + 150 / 30
    q, b = quiet.estimate(t, BOTH), biased.estimate(t, BOTH)
    assert quiet.disagreement_var(q.sensors) < 1.0
    # the difference ≈ 8 mm: about (w_max · 8)² = (60/130 · 8)² ≈ 14 mm² are added
    assert 5.0 < biased.disagreement_var(b.sensors) < 30.0
    assert b.P[0, 0] > q.P[0, 0] + 5.0


def test_the_default_is_not_over_confident_during_a_commanded_raise():
    """The closed-loop raise (the bladder moving the head at up to 2.3 mm/s for ~10 s) was
    where the former default (τ_quiet 1000 s, τ_move 0.5 s) claimed the head at rest:
    ~27 % of its ticks too sure. Fixed seeds; the bench gives the figures."""
    from fusion_svc.bench.scenarios import SCENARIOS, simulate_frames
    from fusion_svc.bench.scoring import score_runs

    raise_ = next(sc for sc in SCENARIOS if sc.name == "raise")
    runs = [(raise_, simulate_frames(raise_, seed=s)) for s in (11, 12)]
    new = score_runs("adaptive", runs)
    old = score_runs(
        "adaptive",
        runs,
        params=ImmParams(q_quiet=0.02, q_move=30.0, tau_quiet=1000.0, tau_move=0.5),
    )
    assert old["nees_above"] > 0.15
    assert new["nees_above"] < 0.10 and new["nees_in_bounds"] > 0.85
