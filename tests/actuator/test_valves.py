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


def test_an_identified_valve_map_is_inverted_so_the_controller_sees_a_linear_valve(tmp_path):
    """With a Hammerstein model's input map (a continuous dead zone of 60 mA here), the
    actuator sends f⁻¹(u): the flow the controller asks for is the flow the valve gives."""
    import dataclasses

    from fusion_svc.actuator.loop import valve_inverse
    from fusion_svc.model import PUBLISHED, DeadBandSaturation, save_model

    f = DeadBandSaturation(dead_band_mA=60.0, saturation_mA=190.0, jump=1.0)
    p = save_model(tmp_path / "m.toml", dataclasses.replace(PUBLISHED, input_nonlinearity=f))
    inv = valve_inverse(str(p))
    for want in (10.0, 50.0, 100.0):  # flow-equivalent mA, inside and above the dead band
        c = map_command(want, "track", ValveLimits(), linearise=inv)
        assert c.inlet_mA == pytest.approx(want + 60.0)
        assert float(f.apply(c.inlet_mA)) == pytest.approx(want)  # the flow asked for
    # the outlet passes through; the drivers' limits still hold after the inverse
    assert map_command(-20.0, "track", ValveLimits(), linearise=inv).outlet_mA == 20.0
    assert map_command(500.0, "track", ValveLimits(), linearise=inv).inlet_mA == 190.0
    # hold and vent ignore the map; a linear model or none leaves commands as they are
    assert map_command(50.0, "hold", ValveLimits(), linearise=inv) == CLOSED
    assert valve_inverse("") is None
    assert valve_inverse(str(save_model(tmp_path / "lin.toml", PUBLISHED))) is None
