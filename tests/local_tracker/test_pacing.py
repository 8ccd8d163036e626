"""Tests of the sources' pacing (fusion_svc/local_tracker/pacing.py)."""

from __future__ import annotations

import pytest

from fusion_svc.local_tracker.pacing import Pacer
from tests.local_tracker.fakeclock import FakeClock


def test_pacer_keeps_absolute_deadlines_and_resyncs_when_late() -> None:
    c = FakeClock()
    p = Pacer(10.0, clock=c, sleep=c.sleep)
    assert p.wait() == 100.0
    c.t += 0.03  # work took 30 ms: sleep 70 ms
    assert p.wait() == pytest.approx(100.1)
    c.t += 0.099
    assert p.wait() == pytest.approx(100.2)  # no drift from the work time
    c.t += 0.35  # far behind: restart from now, count the skipped deadlines
    assert p.wait() == pytest.approx(100.55) and p.skipped == 2
    assert p.wait() == pytest.approx(100.65)


def test_a_little_late_is_delivered_at_once_and_stamped_now() -> None:
    c = FakeClock()
    p = Pacer(10.0, clock=c, sleep=c.sleep)
    p.wait()
    c.t += 0.15  # 50 ms late: within one period, the schedule holds
    assert p.wait() == pytest.approx(100.15) and p.skipped == 0
    assert p.wait() == pytest.approx(100.2)


def test_intervals_follow_a_recorded_timeline() -> None:
    c = FakeClock()
    p = Pacer(20.0, clock=c, sleep=c.sleep)
    times = [p.wait(dt) for dt in (None, 0.05, 0.2, 0.0, 0.05)]
    assert times == pytest.approx([100.0, 100.05, 100.25, 100.25, 100.3])


@pytest.mark.parametrize(
    "rate", [0.0, -1.0, float("nan"), float("inf")], ids=["zero", "negative", "nan", "inf"]
)
def test_bad_rates_are_refused(rate: float) -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        Pacer(rate)


def test_bad_intervals_are_refused() -> None:
    p = Pacer(10.0, clock=FakeClock(), sleep=lambda d: None)
    with pytest.raises(ValueError, match="interval_s"):
        p.wait(-0.1)
