"""The window-mean disagreement test (for cameras with slow errors)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc.central.gate.window import WindowDisagreement


def _feed(test, track, k, za, zb, *, dt=1 / 30):
    """One sample of each camera at tick ``k``; returns the test at that time."""
    t = k * dt
    test.add(track("kinect_v2", t - 0.004, (za, 0.0), z=za, R=60.0, seq=k, K=(0.3, 1.0)))
    test.add(track("xbox360", t - 0.002, (zb, 0.0), z=zb, R=70.0, seq=k, K=(0.3, 1.0)))
    return test.update(t)


def test_window_means_by_hand(track):
    w = WindowDisagreement(window_s=1.0, level_mm=4.0, fill=0.8)
    for k in range(24):  # 0.77 s of samples: less than 0.8 of the window, not full:
        r = _feed(w, track, k, 705.0 if k % 2 else 703.0, 700.0)  # not compared, beam held
        assert r.flagged and math.isnan(r.diff_mm) and math.isnan(r.statistic)
        assert not w.full
    r = _feed(w, track, 24, 705.0, 700.0)
    # time-weighted: the first samples stand for 0.2 s (the cap), the others for 1/30 s
    wts = [0.2] + [1 / 30] * 24
    za = [705.0 if k % 2 else 703.0 for k in range(24)] + [705.0]
    assert r.diff_mm == pytest.approx(np.dot(wts, za) / sum(wts) - 700.0)  # a − b, sorted
    assert w.full and r.flagged and r.threshold == 4.0
    for k in range(25, 100):  # the window slides: 30 samples of each, mean 704 vs 700
        r = _feed(w, track, k, 705.0 if k % 2 else 703.0, 700.0)
    assert r.diff_mm == pytest.approx(4.0, abs=0.04) and len(w._z["xbox360"]) == 30


def test_a_common_motion_cancels_and_a_shift_is_held_then_released(track):
    w = WindowDisagreement(window_s=2.0, level_mm=4.0, release=0.5)

    def ramp(k):  # 9 mm/s, both cameras
        return 700.0 - 0.3 * k

    flags = [(_feed(w, track, k, ramp(k), ramp(k)).flagged, w.full) for k in range(200)]
    assert all(f for f, full in flags if not full)  # held until the window is full
    assert sum(full for _, full in flags) > 140 and not any(f for f, full in flags if full)
    k0 = 200
    for k in range(k0, k0 + 90):  # the Xbox reads 6 mm long from here
        r = _feed(w, track, k, 700.0, 706.0)
    assert r.flagged and r.diff_mm == pytest.approx(-6.0)
    held = []
    for k in range(k0 + 90, k0 + 200):  # it is gone: the mean falls back
        r = _feed(w, track, k, 700.0, 700.0)
        held.append(r.flagged)
    first_off = held.index(False)
    # held while |D| ≥ 2 mm: 6 mm · (remaining share) ≥ 2 → about 2/3 of the 60-sample window
    assert 35 <= first_off <= 45 and not any(held[first_off:])


def test_late_and_rejected_frames_are_ignored(track):
    w = WindowDisagreement(window_s=1.0, level_mm=4.0)
    for k in range(40):
        _feed(w, track, k, 710.0, 700.0)
    n = len(w._z["kinect_v2"])
    w.add(track("kinect_v2", 0.1, (900.0, 0.0), z=900.0, R=60.0, seq=99, K=(0.3, 1.0)))  # late
    w.add(track("kinect_v2", 5.0, (900.0, 0.0), z=900.0, R=60.0, seq=99, K=None))  # rejected
    assert len(w._z["kinect_v2"]) == n and w.update(1.34).diff_mm == pytest.approx(10.0)


def test_a_short_outage_does_not_free_the_beam_over_a_bias(track):
    """Found by review: reset() used to clear the window, and the refilling window read as
    agreement, for ~8 s of a 10 s window, over a bias that was still there."""
    w = WindowDisagreement(window_s=2.0, level_mm=4.0)
    for k in range(120):
        r = _feed(w, track, k, 700.0, 706.0)
    assert r.flagged and w.full
    w.reset()  # the gate: a camera was gone for a moment
    for k in range(140, 150):  # back 0.67 s later, the bias still there
        r = _feed(w, track, k, 700.0, 706.0)
        assert r.flagged
    assert w.full and r.diff_mm == pytest.approx(-6.0)


def test_a_camera_whose_rate_changes_during_a_move_does_not_tilt_its_mean(track):
    """Time-weighted means: the Xbox at 15 Hz before a 10 mm step, at 30 Hz after it."""
    w = WindowDisagreement(window_s=4.0, level_mm=4.0)
    peak = 0.0
    for k in range(600):
        t = k / 30
        z = 700.0 if t < 10.0 else 690.0
        w.add(track("kinect_v2", t, (z, 0.0), z=z, R=60.0, seq=k, K=(0.3, 1.0)))
        if t >= 10.0 or k % 2 == 0:
            w.add(track("xbox360", t + 0.001, (z, 0.0), z=z, R=70.0, seq=k, K=(0.3, 1.0)))
        r = w.update(t + 0.002)
        if w.full:
            peak = max(peak, abs(r.diff_mm))
    assert peak < 0.4  # per-sample means: ~1.4 mm


@pytest.mark.parametrize(
    "kw",
    [{"window_s": 0.0}, {"level_mm": -1.0}, {"release": 1.5}, {"fill": 0.0}],
    ids=["window", "level", "release", "fill"],
)
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match="window test: expected"):
        WindowDisagreement(**kw)


def test_central_uses_it_when_configured():
    from fusion_svc.central.loop import build_core
    from fusion_svc.config import config_from_dict

    core = build_core(
        config_from_dict({"central": {"disagreement_window_s": 10.0, "disagreement_level_mm": 3.5}})
    )
    assert isinstance(core.disagreement, WindowDisagreement)
    assert core.disagreement.window_s == 10.0 and core.disagreement.level == 3.5
