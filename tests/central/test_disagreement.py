"""The CUSUM disagreement test: increments by hand, flag, release, reset, pairing."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.disagreement import CusumDisagreement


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
    assert c.update(10.02).statistic == 0.0           # no kinect_v2 sample yet: waits
    c.add(track("kinect_v2", 10.03, z=706.0, R=60.0, seq=0))
    assert c.update(10.05).statistic > 0.0            # paired with the waiting one
    c.add(track("xbox360", 10.1, z=700.0, R=70.0, seq=1))
    c.update(10.11)
    c.add(track("kinect_v2", 10.3, z=800.0, R=60.0, seq=1))
    g = c.statistic
    assert c.update(10.31).statistic == g             # the Xbox sample aged out: no pair


def test_static_noise_gives_no_alarm(track):
    rng = np.random.default_rng(3)
    c = CusumDisagreement(h=10.0)
    flags = [_feed(c, track, k, 700 + 3.4 * rng.standard_normal(),
                   700 + 4.8 * rng.standard_normal()).flagged for k in range(400)]
    assert not any(flags)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="bias_mm"):
        CusumDisagreement(bias_mm=0.0)
