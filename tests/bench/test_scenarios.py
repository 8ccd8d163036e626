"""The bench's simulated runs: the two simulated trackers and the scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench import scenarios
from fusion_svc.bench.scenarios import TS, ClosedLoopRaise


def test_frames_arrive_out_of_capture_order_across_cameras():
    sc = scenarios.Scenario("s", scenarios.static_truth, duration_s=3.0)
    frames = scenarios.simulate_frames(sc, seed=1)
    assert [f.t_send for f in frames] == sorted(f.t_send for f in frames)
    for s in ("xbox360", "kinect_v2"):
        own = [f.t_capture for f in frames if f.sensor == s]
        assert own == sorted(own) and 80 <= len(own) <= 100  # 30 Hz with jitter
    assert any(a.t_capture > b.t_capture for a, b in zip(frames, frames[1:], strict=False))
    assert frames[-1].K is not None and frames[-1].z is not None


def test_dropout_restarts_the_tracker():
    sc = scenarios.Scenario(
        "d", scenarios.static_truth, duration_s=8.0, dropout=("kinect_v2", 3.0, 5.0)
    )
    v2 = [f for f in scenarios.simulate_frames(sc, seed=2) if f.sensor == "kinect_v2"]
    assert not any(3.0 <= f.t_capture < 5.0 for f in v2)
    first_after = next(f for f in v2 if f.t_capture >= 5.0)
    assert first_after.seq == 0 and first_after.K is None


def test_closed_loop_raise_is_the_plant_under_the_published_lqg():
    r = ClosedLoopRaise()
    d = r.depths
    assert d[0] == pytest.approx(700.0) and len(d) == int(30.0 / TS) + 2
    k10 = int(10.0 / TS)
    assert np.all(d[: k10 + 1] == d[0])  # at rest until the reference moves
    t = np.arange(len(d)) * TS
    # the bladder's own speed: it reaches the new depth in ~6 s, overshoots ~3 mm, and the
    # rate stays well below the 2 s minimum-jerk step's 9.4 mm/s
    assert 4.5 < t[np.argmax(d < 690.0)] - 10.0 < 7.0
    assert 2.0 < 690.0 - d.min() < 4.5
    rate = np.diff(d) / TS
    assert 1.5 < -rate.min() < 3.0
    # the callable joins the samples linearly, with the segment's slope as the rate (at 12 s:
    # the head is moving)
    k = int(12.0 / TS)
    assert d[k + 1] < d[k] - 0.05
    x, v = r((k + 0.25) * TS)
    assert x == pytest.approx(0.75 * d[k] + 0.25 * d[k + 1])
    assert v == pytest.approx((d[k + 1] - d[k]) / TS) and v < -1.0
    assert r(1e6) == (pytest.approx(d[-1]), 0.0) and r(-1.0) == (pytest.approx(d[0]), 0.0)


def test_scenarios_have_unique_names():
    names = [sc.name for sc in scenarios.SCENARIOS]
    assert len(set(names)) == len(names) and {"static", "raise", "step", "bias"} <= set(names)


def test_recorded_errors_replace_the_white_noise_and_outliers_are_gated():
    sc = scenarios.Scenario("s", scenarios.static_truth, duration_s=3.0)
    errs = np.zeros(50)
    errs[20] = 60.0  # far beyond 5σ of the tracker's prediction
    frames = scenarios.simulate_frames(sc, seed=3, noise_seq={"xbox360": errs})
    xb = [f for f in frames if f.sensor == "xbox360"]
    assert len(xb) == 50  # the series ran out: the sensor stops
    assert [f.z - 700.0 for f in xb] == pytest.approx(list(errs))
    assert xb[20].K is None and abs(xb[20].x[0] - 700.0) < 0.5  # left out, not applied
    assert all(f.K is not None for f in xb[1:20] + xb[21:])
    v2 = [f for f in frames if f.sensor == "kinect_v2"]
    assert len(v2) > 80 and np.std([f.z for f in v2]) > 1.0  # the other camera: white noise


def _simulate_frames_before_sim_tracker(sc, *, seed, noise_seq=None):
    """``simulate_frames`` as it was before :class:`SimTracker` (frozen copy, for the test
    below)."""
    import math

    from fusion_svc import motion
    from fusion_svc.bench.scenarios import NOISE_VAR, R_FILTER, Q
    from fusion_svc.wire import TrackFrame

    rng = np.random.default_rng(seed)
    frames = []
    for sensor in ("xbox360", "kinect_v2"):
        R = R_FILTER[sensor]
        sd = math.sqrt(NOISE_VAR[sensor] if sc.noise == "camera" else R)
        t = rng.uniform(0.0, 1 / 30)
        x = P = None
        t_prev, seq = 0.0, 0
        seq_noise = None if noise_seq is None else noise_seq.get(sensor)
        k_noise = 0
        while t < sc.duration_s:
            if sc.dropout and sc.dropout[0] == sensor and sc.dropout[1] <= t < sc.dropout[2]:
                x = None
                seq = 0
                t += 1 / 30
                continue
            d, _ = sc.truth(t)
            if sc.bias and sc.bias[0] == sensor and t >= sc.bias[1]:
                d += sc.bias[2]
            n = sd * rng.standard_normal()
            if seq_noise is not None:
                if k_noise >= len(seq_noise):
                    break
                n, k_noise = float(seq_noise[k_noise]), k_noise + 1
            z = d + n
            if x is None:
                x, P, K = np.array([z, 0.0]), np.diag([R, 1000.0]), None
            else:
                x, P = motion.predict(x, P, t - t_prev, Q)
                S = P[0, 0] + R
                K = None
                if (z - x[0]) ** 2 <= 25.0 * S:
                    K = P[:, 0] / S
                    x = x + K * (z - x[0])
                    P = P - np.outer(K, P[0, :])
                    P = 0.5 * (P + P.T)
            frames.append(
                TrackFrame(
                    src=f"tracker.{sensor}",
                    seq=seq,
                    t_send=t + rng.uniform(0.010, 0.030),
                    sensor=sensor,
                    t_capture=t,
                    x=(float(x[0]), float(x[1])),
                    P=((float(P[0, 0]), float(P[0, 1])), (float(P[1, 0]), float(P[1, 1]))),
                    z=float(z),
                    R=R,
                    K=None if K is None else (float(K[0]), float(K[1])),
                    state="tracking",
                    face=None,
                    fps=30.0,
                    detector="cpu",
                )
            )
            seq += 1
            t_prev = t
            t += max(0.02, 1 / 30 + 0.003 * rng.standard_normal())
    frames.sort(key=lambda f: f.t_send)
    return frames


_OUTLIERS = np.where(np.arange(120) % 37 == 20, 60.0, 0.3 * np.sin(np.arange(120)))


@pytest.mark.parametrize(
    "sc,noise_seq",
    [(s, None) for s in scenarios.SCENARIOS]
    + [
        (scenarios.matched_scenario(7, duration_s=4.0), None),
        (
            scenarios.Scenario("rec", scenarios.static_truth, duration_s=6.0),
            {"kinect_v2": _OUTLIERS},
        ),
    ],
    ids=[s.name for s in scenarios.SCENARIOS] + ["matched", "noise_seq"],
)
def test_sim_tracker_keeps_simulate_frames_bit_identical(sc, noise_seq):
    for seed in (0, 2015):
        new = scenarios.simulate_frames(sc, seed=seed, noise_seq=noise_seq)
        old = _simulate_frames_before_sim_tracker(sc, seed=seed, noise_seq=noise_seq)
        assert len(new) == len(old) > 0
        assert new == old  # frozen dataclasses: every field, floats to the last bit


def test_sim_tracker_runs_online_in_steps():
    """Stepping a tracker in pieces gives the frames of one pass, and asks the truth at each
    capture time, in order."""
    asked = []

    def truth(t):
        asked.append(t)
        return 700.0 + 0.5 * t

    one = scenarios.SimTracker("xbox360", np.random.default_rng(4), noise_sd=3.0)
    whole = one.frames_until(5.0, lambda t: 700.0 + 0.5 * t)
    two = scenarios.SimTracker("xbox360", np.random.default_rng(4), noise_sd=3.0)
    pieces = [f for k in range(1, 105) for f in two.frames_until(k * TS, truth)]
    assert pieces == [f for f in whole if f.t_capture < 104 * TS]
    assert asked == sorted(asked) and asked == [f.t_capture for f in pieces]
    assert all(f.t_capture < f.t_send <= f.t_capture + 0.030 for f in pieces)
