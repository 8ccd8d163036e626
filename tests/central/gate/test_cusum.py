"""The CUSUM disagreement test: increments by hand, flag, release, reset, pairing."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.gate.cusum import CusumDisagreement


def _feed(test, track, k, za, zb, *, t0=10.0):
    t = t0 + 0.048 * k
    test.add(track("kinect_v2", t - 0.02, (za, 0.0), z=za, R=60.0, seq=k))
    test.add(track("xbox360", t - 0.01, (zb, 0.0), z=zb, R=70.0, seq=k))
    return test.update(t)


def test_increments_by_hand(track):
    c = CusumDisagreement(bias_mm=5.0, h=10.0)
    r = _feed(c, track, 0, 704.0, 700.0)
    # d = 4 (kinect_v2 − xbox360, sorted), v = 60 + 70 (declared R until innovations are known)
    assert c.g_pos == pytest.approx((5 * 4 - 12.5) / 130.0)
    assert c.g_neg == 0.0 and r.statistic == c.g_pos and not r.flagged
    assert r.diff_mm == 4.0


def test_flags_a_bias_holds_then_releases(track):
    c = CusumDisagreement(bias_mm=5.0, h=3.0, release=3)
    ks = iter(range(1000))
    for _ in range(11):  # LLR (5·9 − 12.5)/130 = 0.25 per tick at d = 9: 12 ticks to h
        assert not _feed(c, track, next(ks), 709.0, 700.0).flagged
    assert _feed(c, track, next(ks), 709.0, 700.0).flagged
    for _ in range(30):  # capped at 2h: the flag stays while the bias lasts
        r = _feed(c, track, next(ks), 709.0, 700.0)
    assert r.flagged and r.statistic == pytest.approx(6.0)
    released = None
    for j in range(60):  # the bias is gone: d = 0, −12.5/130 per tick
        if not _feed(c, track, next(ks), 700.0, 700.0).flagged:
            released = j
            break
    # from the cap 6 down to < h/2 = 1.5 takes at most 47 ticks at the declared R (fewer once
    # R̂ is known: these frames have ν ≡ 0, R̂ at its floor), then 3 ticks below
    assert released is not None and 3 <= released <= 46 + 2


def test_both_signs_and_reset(track):
    c = CusumDisagreement(bias_mm=5.0, h=1.0)
    for k in range(5):
        r = _feed(c, track, k, 690.0, 700.0)
    assert r.flagged and c.g_neg > 1.0 and c.g_pos == 0.0
    c.reset()
    assert (c.statistic, c.flagged) == (0.0, False)


def test_unpaired_samples_wait_then_age_out(track):
    c = CusumDisagreement(max_age_s=0.1)
    c.add(track("xbox360", 10.0, z=700.0, R=70.0, seq=0))
    assert c.update(10.02).statistic == 0.0  # no kinect_v2 sample yet: waits
    c.add(track("kinect_v2", 10.03, z=706.0, R=60.0, seq=0))
    assert c.update(10.05).statistic > 0.0  # paired with the waiting one
    c.add(track("xbox360", 10.1, z=700.0, R=70.0, seq=1))
    c.update(10.11)
    c.add(track("kinect_v2", 10.3, z=800.0, R=60.0, seq=1))
    g = c.statistic
    assert c.update(10.31).statistic == g  # the Xbox sample aged out: no pair


def test_static_noise_gives_no_alarm(track):
    rng = np.random.default_rng(3)
    c = CusumDisagreement(h=10.0)
    flags = [
        _feed(
            c, track, k, 700 + 3.4 * rng.standard_normal(), 700 + 4.8 * rng.standard_normal()
        ).flagged
        for k in range(400)
    ]
    assert not any(flags)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="bias_mm"):
        CusumDisagreement(bias_mm=0.0)


# --- the cross test ------------------------------------------------------------------------

SD = {"xbox360": 22.7**0.5, "kinect_v2": 11.5**0.5}


def _run(test, track, seconds, depth, *, seed=5, t0=10.0):
    """Both cameras at 30 Hz (the Xbox 11 ms after the v2) with the real noise, ticks every
    48 ms; ``depth(sensor, t)`` is what the camera would read without noise. The frames carry
    the true depth as their track, so the noise estimate converges to the real variance."""
    rng = np.random.default_rng(seed)
    frames = []
    for s, lag in (("kinect_v2", 0.0), ("xbox360", 0.011)):
        for k in range(int(seconds * 30)):
            t = t0 + lag + k / 30
            z = depth(s, t) + SD[s] * rng.standard_normal()
            frames.append(track(s, t, (depth(s, t), 0.0), z=z, R=SD[s] ** 2, seq=k))
    frames.sort(key=lambda f: f.t_capture)
    out, i, t = [], 0, t0
    while t < t0 + seconds:
        t += 0.048
        while i < len(frames) and frames[i].t_capture <= t:
            test.add(frames[i])
            i += 1
        out.append((t, test.update(t)))
    return out


def _first_flag(rows, after=-np.inf):
    return next(((t, r) for t, r in rows if r.flagged and t >= after), (None, None))


def test_quiet_track_is_the_kalman_filter():
    from fusion_svc import motion
    from fusion_svc.central.fusion.noise import cwna_noise
    from fusion_svc.central.gate.quiet_track import QuietTrack

    q, R = 0.05, 20.0
    qt = QuietTrack(1.0, 700.0, R)
    x, P = np.array([700.0, 0.0]), np.diag([R, 100.0])
    for k, z in enumerate([701.0, 699.5, 703.0, 702.0], start=1):
        t = 1.0 + k / 30
        F = motion.transition(1 / 30)
        x, P = F @ x, F @ P @ F.T + cwna_noise(1 / 30, q)
        K = P[:, 0] / (P[0, 0] + R)
        x, P = x + K * (z - x[0]), P - np.outer(K, P[0, :])
        qt.update(t, z, R, q)
    assert (qt.d, qt.v) == pytest.approx(tuple(x), rel=1e-12)
    assert (qt.pdd, qt.pdv, qt.pvv) == pytest.approx((P[0, 0], P[0, 1], P[1, 1]), rel=1e-12)
    d, v, a, b, c = qt.predict(qt.t + 0.5, q)
    F = motion.transition(0.5)
    Pp = F @ P @ F.T + cwna_noise(0.5, q)
    assert (d, a, b, c) == pytest.approx((x[0] + 0.5 * x[1], Pp[0, 0], Pp[0, 1], Pp[1, 1]))


def test_cross_increment_by_hand(track):
    c = CusumDisagreement(h_fast=100.0, h_restart=1e9)
    _run(c, track, 6.0, lambda s, t: 700.0)  # both references settled
    assert max(r.pdd for r in c.refs.values()) <= c.settle_mm2
    g0 = list(c.g_cross["kinect_v2"])
    t = 16.1
    d, _, pdd, _, _ = c.refs["xbox360"].predict(t, c.q_ref)
    R = c.noise.R("kinect_v2")
    c.add(track("kinect_v2", t, (700.0, 0.0), z=706.0, R=11.5, seq=1000))
    c.update(t + 0.01)
    e, v = 706.0 - d, pdd + R
    assert c.g_cross["kinect_v2"][0] == pytest.approx(max(0.0, g0[0] + (5 * e - 12.5) / v))
    assert c.g_cross["kinect_v2"][1] == pytest.approx(max(0.0, g0[1] + (-5 * e - 12.5) / v))


def _flags(sc, seed, **kw):
    """(t, Disagreement) per tick with two healthy tracks: the bench's simulated trackers
    (real camera noise, jitter, delays) through central's tick order."""
    from fusion_svc.bench.scenarios import simulate_frames
    from fusion_svc.bench.scoring import arrivals
    from fusion_svc.central.gate.health import SafetyMonitor

    test, safety = CusumDisagreement(**kw), SafetyMonitor(timeout_s=0.5)
    rows = []
    for t, new in arrivals(sc, simulate_frames(sc, seed=seed)):
        for f in new:
            safety.add(f)
            test.add(f)
        if len(safety.assess(t).healthy) == 2:
            rows.append((t, test.update(t)))
    return rows


@pytest.mark.parametrize("sensor", ["kinect_v2", "xbox360"])
def test_a_biased_camera_is_flagged_named_and_sooner(sensor):
    from fusion_svc.bench.scenarios import Scenario, static_truth

    sc = Scenario("bias", static_truth, duration_s=13.0, bias=(sensor, 10.0, 5.0))
    fast_t, slow_t = [], []
    for seed in range(5):
        fast, slow = _flags(sc, seed), _flags(sc, seed, h_fast=0.0)
        assert not any(r.flagged for t, r in fast if t < 10.0)
        assert fast[-1][1].flagged and fast[-1][1].suspect == sensor  # named, held
        assert slow[-1][1].flagged and slow[-1][1].suspect is None
        fast_t.append(_first_flag(fast)[0] - 10.0)
        slow_t.append(_first_flag(slow)[0] - 10.0)
    assert np.median(fast_t) < np.median(slow_t) < 2.0


def test_a_head_motion_is_not_a_disagreement():
    from fusion_svc.bench.scenarios import SCENARIOS

    step = next(sc for sc in SCENARIOS if sc.name == "step")  # the 10 mm raise at 10 s
    for seed in range(4):
        assert not any(r.flagged for _, r in _flags(step, seed)), seed
        # without restarting the references, their lag after the raise trips the test
        rows = _flags(step, seed, h_restart=1e9)
        assert max(r.fast_statistic for t, r in rows if t > 12.0) > 10.0


def test_an_offset_from_the_start_flags_but_names_nobody(track):
    rows = _run(
        CusumDisagreement(), track, 6.0, lambda s, t: 700.0 + (8.0 if s == "xbox360" else 0.0)
    )
    t, r = _first_flag(rows)
    assert t is not None and r.suspect is None


def test_cross_test_settings_are_refused():
    with pytest.raises(ValueError, match="guard"):
        CusumDisagreement(guard=1.5)
    with pytest.raises(ValueError, match="q_ref"):
        CusumDisagreement(q_ref=0.0)
    with pytest.raises(ValueError, match="h_restart"):
        CusumDisagreement(h_restart=0.0)  # no jumps: no camera could ever be named


def test_a_slow_controlled_approach_is_rarely_a_disagreement():
    # the references lag a slow approach; the other camera's cross test then drifts as if
    # biased. Only the jump and confirmation conditions keep it quiet (the bench measures
    # the rate over more runs: `disagreement.tests["cusum+cross"]`)
    from fusion_svc.bench.disagreement import _approach
    from fusion_svc.bench.scenarios import Scenario

    sc = Scenario("approach", _approach(3.0), duration_s=25.0)
    episodes = 0
    for seed in range(8):
        f = np.array([r.flagged for _, r in _flags(sc, 100 + seed)], dtype=int)
        episodes += int(np.sum(np.diff(np.r_[0, f]) > 0))
    assert episodes <= 1


@pytest.mark.parametrize(
    "t_cross, named", [(2.5, "xbox360"), (3.5, None)], ids=["within-2-s", "too-late"]
)
def test_a_camera_is_named_only_early_in_an_episode(t_cross, named):
    d = CusumDisagreement()
    d._cross_suspect = lambda: (False, None)
    d.g_pos = 20.0  # the difference test flags at 1 s, naming nobody
    r = d.update(1.0)
    assert r.flagged and r.suspect is None and d.t_up == 1.0
    d._cross_suspect = lambda: (True, "xbox360")  # the cross test would name the Xbox
    r = d.update(t_cross)
    assert r.flagged and r.suspect == named
    d.g_pos, d._cross_suspect = 0.0, lambda: (False, None)
    for k in range(d.release):  # the flag drops, and the episode with it
        r = d.update(4.0 + 0.048 * k)
    assert not r.flagged and d.t_up is None
    d.g_pos = 20.0
    d.update(5.0)
    d.reset()  # a sensor left: the episode is forgotten too
    assert d.t_up is None and not d.flagged
    with pytest.raises(ValueError, match="name_window_s"):
        CusumDisagreement(name_window_s=-1.0)


def test_a_lasting_bias_left_unnamed_stays_unnamed():
    """A run where the cross test, without the naming window, blamed the unbiased Xbox ~10 s
    into a lasting v2 bias (the first flag named nobody): the fusion was left with the
    biased camera alone. With the window both stay in, and the beam stays held."""
    import math

    from fusion_svc.bench.disagreement import bias_outcome
    from fusion_svc.bench.scenarios import Scenario, simulate_frames, static_truth

    sc = Scenario("bias", static_truth, duration_s=30.0, bias=("kinect_v2", 10.0, -5.0))
    runs = {"kinect_v2": [(sc, simulate_frames(sc, seed=777 + 1509))], "xbox360": []}
    old = bias_outcome(runs, make=lambda: CusumDisagreement(name_window_s=math.inf))
    new = bias_outcome(runs)
    assert old["kinect_v2"]["ended_with"]["shifted"] == 1
    assert new["kinect_v2"]["ended_with"]["both"] == 1 and new["kinect_v2"]["not_held"] == 0
    assert new["kinect_v2"]["released"] == 0
