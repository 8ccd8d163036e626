"""Safety gating: healthy sensors, hold, and the χ² disagreement test."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.safety import DisagreementTest, SafetyMonitor

T = 0.5


def test_no_frame_means_hold_with_beam_hold():
    d = SafetyMonitor(timeout_s=T).assess(100.0)
    assert (d.mode, d.beam_hold, d.healthy) == ("hold", True, ())
    assert "no healthy sensor" in d.reason and "xbox360 no frame yet" in d.reason


def test_fresh_tracking_sensors_are_healthy(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("xbox360", 100.0))
    m.add(track("kinect_v2", 100.2))
    d = m.assess(100.3)
    assert (d.mode, d.beam_hold, d.healthy, d.reason) == (
        "track", False, ("xbox360", "kinect_v2"), "")


def test_a_silent_sensor_leaves_and_the_other_carries_on(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("xbox360", 100.0))
    m.add(track("kinect_v2", 100.4))
    d = m.assess(100.6)
    assert d.mode == "track" and d.healthy == ("kinect_v2",) and not d.beam_hold
    assert "silent for 0.60 s" in d.sensors[0].reason
    d = m.assess(101.0)
    assert d.mode == "hold" and d.beam_hold and "kinect_v2 silent" in d.reason


@pytest.mark.parametrize("state", ["lost", "warming_up"], ids=["lost", "warming_up"])
def test_lost_and_warming_up_never_enter(track, state):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("kinect_v2", 100.0, state=state, z=None, K=None))
    d = m.assess(100.01)
    assert d.mode == "hold" and f"state {state}" in d.reason


def test_searching_stays_only_within_the_timeout_of_its_last_measurement(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("kinect_v2", 100.0))
    m.add(track("kinect_v2", 100.3, state="searching", z=None, K=None))
    assert m.assess(100.35).healthy == ("kinect_v2",)
    m.add(track("kinect_v2", 100.6, state="searching", z=None, K=None))
    d = m.assess(100.61)
    assert d.mode == "hold" and "searching with no face" in d.reason


def test_rejoin_after_a_gap(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("kinect_v2", 100.0))
    assert m.assess(101.0).mode == "hold"
    m.add(track("kinect_v2", 101.0))
    assert m.assess(101.01).mode == "track"


def test_an_older_frame_does_not_roll_the_state_back(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("kinect_v2", 100.2))
    m.add(track("kinect_v2", 100.1, state="lost", z=None, K=None))
    assert m.assess(100.3).healthy == ("kinect_v2",)


def test_disagreement_keeps_tracking_but_holds_the_beam(track):
    m = SafetyMonitor(timeout_s=T)
    m.add(track("kinect_v2", 100.0))
    d = m.assess(100.01, disagreement="tracks disagree")
    assert (d.mode, d.beam_hold, d.reason) == ("track", True, "tracks disagree")


def _xy(d_mm: float, v: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    return np.array([700.0 + d_mm, v]), np.array([700.0, 0.0])


def test_chi2_before_learning_uses_the_declared_covariance():
    t = DisagreementTest(alpha=1e-4)
    T = np.diag([4.0, 16.0])
    r = t.update(*_xy(6.0, 4.0), T)
    assert t.scale == 1.0 and r.statistic == pytest.approx(36.0 / 4.0 + 16.0 / 16.0)
    assert not r.flagged and r.threshold == pytest.approx(18.42, abs=0.01)
    assert t.update(*_xy(9.0), T).flagged
    with pytest.raises(ValueError, match="expected shapes"):
        t.update(np.zeros(3), np.zeros(3), np.eye(3))


def test_chi2_learns_the_scale_flags_a_bias_and_holds_it():
    rng = np.random.default_rng(1)
    t = DisagreementTest(alpha=1e-4, min_history=100, guard=40, release=10)
    T = np.diag([9.0, 36.0])  # declared; the real spread is 1 mm and 2 mm/s: 9× too large
    quiet = [t.update(*_xy(rng.normal(0, 1.0), rng.normal(0, 2.0)), T).flagged
             for _ in range(400)]
    episodes = sum(1 for a, b in zip([False] + quiet, quiet) if b and not a)
    assert episodes <= 1  # alpha = 1e-4 per tick; each episode held by the hysteresis
    assert t.scale == pytest.approx(1 / 9, rel=0.25)
    # a 5 mm bias: 5² / (9 · 1/9) = 25 > 18.4, flagged at once; the bias is not learnt
    res = [t.update(*_xy(5.0 + rng.normal(0, 1.0), rng.normal(0, 2.0)), T) for _ in range(50)]
    assert res[0].flagged and sum(r.flagged for r in res) >= 48
    assert t.scale == pytest.approx(1 / 9, rel=0.25)
    # bias gone: the flag drops after `release` quiet ticks, not before
    after = [t.update(*_xy(rng.normal(0, 0.3)), T).flagged for _ in range(30)]
    assert after[:5] == [True] * 5 and not after[-1]


def test_chi2_never_more_sensitive_than_the_floor():
    t = DisagreementTest(min_history=1, guard=0, c_min=0.05)
    for _ in range(10):
        t.update(*_xy(0.0), np.eye(2))  # identical tracks: learnt spread 0
    assert t.scale == 0.05
    with pytest.raises(ValueError, match="window"):
        DisagreementTest(window=0)
    with pytest.raises(ValueError, match="min_history"):
        DisagreementTest(min_history=5000)


def _said(flagged, suspect=None):
    from fusion_svc.central.disagreement import Disagreement
    return Disagreement(0.0, 10.0, flagged, 0.0, 0.0, suspect)


def test_a_shifted_camera_stays_out_until_the_cameras_agree():
    from fusion_svc.central.safety import ShiftedCamera
    both = ("xbox360", "kinect_v2")
    s = ShiftedCamera(clear_s=2.0)
    assert s.trusted(both) == both
    s.update(10.0, _said(True, "xbox360"))
    assert s.trusted(both) == ("kinect_v2",)
    s.update(10.5, None)                          # kinect_v2 gone: the test cannot run
    assert s.trusted(("xbox360",)) == ()          # the shifted one alone is not trusted
    s.update(11.0, _said(False))                  # both back, quiet...
    s.update(12.5, _said(True))                   # ...then flagged again (unnamed): restart
    s.update(13.0, _said(False))
    s.update(14.9, _said(False))
    assert s.name == "xbox360"                    # 1.9 s of agreement: not yet
    s.update(15.0, _said(False))
    assert s.name is None and s.trusted(both) == both
    with pytest.raises(ValueError, match="clear_s"):
        ShiftedCamera(clear_s=-1.0)


class _Counting:
    """A disagreement test that names ``kinect_v2`` on its first run, then is quiet."""

    def __init__(self):
        self.updates = self.resets = 0

    def update(self, t):
        from fusion_svc.central.disagreement import Disagreement
        self.updates += 1
        first = self.updates == 1
        return Disagreement(0.0, 10.0, first, 0.0, 0.0, "kinect_v2" if first else None)

    def reset(self):
        self.resets += 1


def test_camera_gate_runs_the_test_only_on_two_cameras():
    from fusion_svc.central.safety import CameraGate
    test = _Counting()
    gate = CameraGate(test, clear_s=1.0)
    res, trusted = gate.update(0.0, ("kinect_v2", "xbox360"))
    assert res.flagged and trusted == ("xbox360",) and test.updates == 1
    res, trusted = gate.update(0.5, ("xbox360",))               # one camera: no test
    assert res is None and trusted == ("xbox360",) and test.resets == 1
    for k in range(10):                                         # quiet, but only 0.9 s
        res, trusted = gate.update(0.6 + 0.1 * k, ("kinect_v2", "xbox360"))
    assert trusted == ("xbox360",)
    _, trusted = gate.update(1.7, ("kinect_v2", "xbox360"))     # 1.1 s of agreement
    assert trusted == ("kinect_v2", "xbox360")
    assert CameraGate().update(0.0, ("xbox360",)) == (None, ("xbox360",))   # no test at all
