import math

import pytest

from fusion_svc.actuator.valves import CLOSED, ValveCurrents, ValveLimits, map_command
from fusion_svc.actuator.watchdog import Watchdog

LIM = ValveLimits(190.0, 150.0)


@pytest.mark.parametrize(
    "u,mode,expected",
    [
        (120.0, "track", ValveCurrents(120.0, 0.0)),
        (500.0, "track", ValveCurrents(190.0, 0.0)),
        (-80.0, "track", ValveCurrents(0.0, 80.0)),
        (-500.0, "track", ValveCurrents(0.0, 150.0)),
        (120.0, "hold", CLOSED),
        (120.0, "vent", ValveCurrents(0.0, 150.0)),
        (math.nan, "track", CLOSED),
        (120.0, "bogus", CLOSED),
    ],
    ids=["inlet", "inlet-limit", "outlet", "outlet-limit", "hold", "vent", "nan", "bad-mode"],
)
def test_map_command(u, mode, expected):
    assert map_command(u, mode, LIM) == expected


def test_never_both_valves_open():
    for u in range(-300, 301, 7):
        c = map_command(float(u), "track", LIM)
        assert c.inlet_mA == 0.0 or c.outlet_mA == 0.0


def test_watchdog():
    w = Watchdog(0.25)
    assert w.expired(0.0)  # nothing moves before the first command
    w.feed(1.0)
    assert not w.expired(1.2)
    assert w.expired(1.26) and w.trips == 1
    assert w.expired(1.3) and w.trips == 1
    w.feed(1.4)
    assert not w.expired(1.5)
    with pytest.raises(ValueError, match="timeout_s"):
        Watchdog(0.0)
