"""The actuator's health as central sees it, and the beam permit rule (pure)."""

import pytest

from fusion_svc.central.gate.health import ActuatorHealth, Permit, beam_permit
from fusion_svc.wire import ActuatorFrame


def frame(t_send, state="track", inlet=100.0, outlet=0.0, reason=""):
    return ActuatorFrame("actuator", 0, t_send, state, inlet, outlet, reason)


def test_a_fresh_applying_frame_with_the_command_delivered_is_healthy():
    h = ActuatorHealth(max_age_s=0.15)
    assert h.add(frame(10.0), 10.01)
    assert h.problem(10.1, delivered=True) == ""


@pytest.mark.parametrize(
    "f,now,delivered,match",
    [
        (None, 10.0, True, "no frame from the actuator yet"),
        (frame(10.0), 10.16, True, "actuator silent for 160 ms \\(limit 150 ms\\)"),
        (frame(10.0), 10.05, False, "command pipe has no reader"),
        (frame(10.0, "fault", None, None, "link lost"), 10.05, True, "state fault: link lost"),
        (frame(10.0, "estop", 0.0, 0.0), 10.05, True, "state estop"),
        (frame(10.0, "hold", 0.0, 0.0, "watchdog"), 10.05, True, "state hold: watchdog"),
        (frame(10.0, "track", None, 0.0), 10.05, True, "cannot say what it applies"),
    ],
    ids=["none", "stale", "undelivered", "fault", "estop", "hold", "unknown-applied"],
)
def test_the_actuator_is_not_trusted_when(f, now, delivered, match):
    import re

    h = ActuatorHealth(max_age_s=0.15)
    if f is not None:
        h.add(f, f.t_send)
    assert re.search(match, h.problem(now, delivered=delivered))


def test_a_future_dated_frame_is_refused_and_an_older_one_never_replaces_the_newest():
    h = ActuatorHealth(max_age_s=0.15)
    assert not h.add(frame(1e9), 10.0)  # would stay "fresh" for ever
    assert h.refused == 1 and h.newest is None
    assert h.add(frame(10.0), 10.0)
    assert not h.add(frame(9.9, "track"), 10.01)
    assert h.newest.t_send == 10.0
    assert h.problem(10.2, delivered=True).startswith("actuator silent")


@pytest.mark.parametrize(
    "kw,expected",
    [
        (dict(estop="e-stop (hold) by me", actuator="silent", tick_code="startup"), "estop"),
        (dict(actuator="silent", tick_code="startup"), "actuator"),
        (dict(tick_code="position"), "position"),
        (dict(tick_hold=True), "held"),
        ({}, ""),
    ],
    ids=["estop-first", "actuator-next", "tick", "hold-without-code", "permit"],
)
def test_the_permit_rule(kw, expected):
    args = dict(tick_hold=False, tick_code="", tick_reason="", actuator="", estop="") | kw
    if args["tick_code"]:
        args["tick_hold"] = True
    p = beam_permit(**args)
    assert p == (Permit(True, "", "") if not expected else Permit(False, expected, p.detail))
    assert p.permit == (expected == "") and (p.detail != "") == (expected != "")


@pytest.mark.parametrize(
    "f,now,forced",
    [
        (None, 10.0, ""),
        (frame(10.0), 10.05, ""),
        (frame(10.0, "hold", 0.0, 0.0, "waiting for the first valid command"), 10.05, ""),
        (frame(10.0, "fault", None, None, "link lost"), 10.05, "state fault: link lost"),
        (frame(10.0, "estop", 0.0, 0.0), 10.05, "state estop"),
        (frame(10.0, "fault", None, None, "link lost"), 10.2, ""),  # stale: not known
    ],
    ids=["none", "track", "waiting", "fault", "estop", "stale-fault"],
)
def test_the_valves_are_forced_only_in_fault_or_estop(f, now, forced):
    h = ActuatorHealth(max_age_s=0.15)
    if f is not None:
        h.add(f, f.t_send)
    got = h.forced(now)
    assert (forced in got) if forced else got == ""
