"""Sensor health (central/gate/health.py): healthy sensors, hold, the beam held on disagreement."""

from __future__ import annotations

import pytest

from fusion_svc.central.gate.health import SafetyMonitor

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
        "track",
        False,
        ("xbox360", "kinect_v2"),
        "",
    )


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
