"""Tests of the track state machine (fusion_svc/local_tracker/state.py)."""

import pytest

from fusion_svc.local_tracker.state import Phase, next_phase, start

W, L = 1.0, 0.5


def run(events, t0=100.0):
    """Phases after frames (dt, measured) starting at t0."""
    p, t, out = start(t0), t0, []
    for dt, measured in events:
        t += dt
        p = next_phase(p, t, measured, warmup_s=W, lost_after_s=L)
        out.append(p.state)
    return out


def test_warming_up_lasts_warmup_s_then_tracking():
    assert run([(0.0, True), (0.5, True), (0.49, True), (0.02, True)]) == [
        "warming_up",
        "warming_up",
        "warming_up",
        "tracking",
    ]


def test_tracking_to_searching_to_lost_and_back():
    states = run(
        [
            (0.0, True),
            (1.0, True),  # tracking at t0 + 1
            (0.1, False),
            (0.3, False),  # 0.4 s without: searching
            (0.2, False),  # 0.6 s without (>= L): lost
            (0.1, False),  # stays lost
            (0.1, True),  # a measurement: tracking
            (0.1, False),
        ]
    )  # searching again
    assert states == [
        "warming_up",
        "tracking",
        "searching",
        "searching",
        "lost",
        "lost",
        "tracking",
        "searching",
    ]


def test_searching_returns_to_tracking():
    assert run([(0.0, True), (1.2, True), (0.1, False), (0.1, True)])[-2:] == [
        "searching",
        "tracking",
    ]


def test_never_measured_after_warmup_is_lost():
    assert run([(0.0, False), (0.5, False), (0.6, False)]) == ["warming_up", "warming_up", "lost"]


def test_measurement_during_warmup_is_remembered():
    p = next_phase(start(0.0), 0.2, True, warmup_s=W, lost_after_s=L)
    assert p == Phase("warming_up", 0.0, 0.2)
    # after warm-up, 0.9 s since the last measurement (>= L): lost, not searching
    assert next_phase(p, 1.1, False, warmup_s=W, lost_after_s=L).state == "lost"
    assert next_phase(p, 1.1, True, warmup_s=W, lost_after_s=L).state == "tracking"


@pytest.mark.parametrize("measured", [True, False], ids=["measured", "missed"])
def test_zero_warmup(measured):
    p = next_phase(start(0.0), 0.0, measured, warmup_s=0.0, lost_after_s=L)
    assert p.state == ("tracking" if measured else "lost")
