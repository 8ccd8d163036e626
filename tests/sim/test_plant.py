import numpy as np
import pytest

from fusion_svc.model import PUBLISHED
from fusion_svc.sim.plant import BladderPlant, Valve


def test_published_model_dc_gain_and_poles():
    assert PUBLISHED.dc_gain_m_per_mA * 1000 == pytest.approx(-0.42, abs=0.001)
    poles = np.linalg.eigvals(PUBLISHED.A)
    assert np.abs(poles) == pytest.approx([0.99413, 0.99413], abs=1e-5)


def test_rest_state_is_steady():
    p = BladderPlant()
    s = p.rest_state()
    assert s.depth_mm == pytest.approx(700.0)
    s2 = p.step(s, 100.0)
    assert s2.depth_mm == pytest.approx(700.0, abs=1e-9)


def test_step_response_matches_linear_model_inside_the_band():
    p = BladderPlant()
    s = p.rest_state()
    for _ in range(3000):
        s = p.step(s, 123.8)
    assert s.depth_mm == pytest.approx(700.0 - 0.42012 * 23.8, abs=0.01)


@pytest.mark.parametrize(
    "u,eff",
    [
        (0.0, 0.0),
        (59.9, 0.0),
        (60.0, 60.0),
        (150.0, 150.0),
        (250.0, 190.0),
        (-50.0, -50.0),
        (-400.0, -190.0),
    ],
    ids=["zero", "dead-band", "opens", "linear", "saturated", "outlet", "outlet-saturated"],
)
def test_valve_map(u, eff):
    assert Valve(60.0, 190.0).effective(u) == eff


def test_dead_band_leaves_offset_the_linear_model_does_not_predict():
    p = BladderPlant()
    s = p.rest_state()
    for _ in range(3000):
        s = p.step(s, 40.0)  # inside the dead band: no flow at all
    assert s.depth_mm == pytest.approx(p.zero_flow_mm, abs=0.01)
    linear = 700.0 + 0.42012 * (100.0 - 40.0)
    assert abs(s.depth_mm - linear) > 15.0


def test_travel_limits():
    p = BladderPlant(travel_mm=20.0)
    s = p.rest_state()
    lo, hi = p.limits_mm
    for _ in range(3000):
        s = p.step(s, -190.0)
        assert lo <= s.depth_mm <= hi
    assert s.depth_mm == pytest.approx(hi)
    for _ in range(3000):
        s = p.step(s, 190.0)
        assert lo <= s.depth_mm <= hi
    assert s.depth_mm == pytest.approx(lo)


@pytest.mark.parametrize("push", [190.0, -190.0], ids=["at-closest", "at-empty"])
def test_leaves_the_stop_as_soon_as_the_input_allows(push):
    p = BladderPlant(travel_mm=60.0)  # stops at 682 and 742 mm; the operating point is 700
    s = p.rest_state()
    for _ in range(2000):
        s = p.step(s, push)
    at_stop = s.depth_mm
    assert min(abs(at_stop - lim) for lim in p.limits_mm) < 1e-9
    for _ in range(5):
        s = p.step(s, 100.0)  # the operating point lies inside the travel
    assert abs(s.depth_mm - at_stop) > 0.01
    for _ in range(3000):
        s = p.step(s, 100.0)
    assert s.depth_mm == pytest.approx(700.0, abs=0.01)


def test_leak_is_a_constant_deflating_flow_and_off_by_default():
    plain, leaky = BladderPlant(), BladderPlant(leak_mA=5.0)
    assert plain.leak_mA == 0.0
    assert leaky.rest_state().depth_mm == pytest.approx(700.0)  # the leak-free operating point
    s = leaky.rest_state()
    for _ in range(3000):
        s = leaky.step(s, 100.0)
        assert s.u_eff_mA == pytest.approx(95.0)
    assert s.depth_mm == pytest.approx(700.0 + 0.42012 * 5.0, abs=0.01)  # sinks, then settles
    with pytest.raises(ValueError, match="leak_mA"):
        BladderPlant(leak_mA=-1.0)
