"""The control bench's plant variants: the c2d round trip, slow_x2, the gains, the leak."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion_svc.bench import plants
from fusion_svc.model import PUBLISHED
from fusion_svc.sim.plant import BladderPlant


def test_continuous_round_trip_reproduces_the_published_model():
    A_c, B_c = plants.to_continuous(PUBLISHED)
    back = plants.to_discrete(A_c, B_c, PUBLISHED)
    assert back.A == pytest.approx(PUBLISHED.A, abs=1e-12)
    assert back.B == pytest.approx(PUBLISHED.B, rel=1e-9)
    n = 1000  # 48 s, about six time constants
    assert plants.step_response_mm(back, n) == pytest.approx(
        plants.step_response_mm(PUBLISHED, n), abs=1e-9
    )
    # the continuous poles are the discrete ones' logarithms
    z = np.sort_complex(np.log(PUBLISHED.poles()) / PUBLISHED.ts)
    assert np.sort_complex(np.linalg.eigvals(A_c)) == pytest.approx(z, abs=1e-9)


def test_slow_x2_has_twice_the_time_constant_and_the_same_dc_gain():
    slow = plants.slowed(PUBLISHED, 2.0)
    assert plants.time_constant_s(slow) == pytest.approx(
        2.0 * plants.time_constant_s(PUBLISHED), rel=1e-9
    )
    assert slow.dc_gain_m_per_mA == pytest.approx(PUBLISHED.dc_gain_m_per_mA, rel=1e-9)
    # a step held constant: the slow plant at 2k·Ts is the nominal one at k·Ts
    nominal = plants.step_response_mm(PUBLISHED, 500)
    assert plants.step_response_mm(slow, 1000)[::2] == pytest.approx(nominal, abs=1e-9)


def test_to_continuous_refuses_a_pole_on_the_negative_axis():
    bad = plants.gain_scaled(PUBLISHED, 1.0)
    bad = type(bad)(A=np.array([[-0.5]]), B=np.array([[1.0]]), C=np.array([[1.0]]), ts=0.048)
    with pytest.raises(ValueError, match="real logarithm"):
        plants.to_continuous(bad)


@pytest.mark.parametrize("g", [0.3, 3.0], ids=["x0.3", "x3"])
def test_gain_variants_scale_b_keep_the_poles_and_the_operating_point(g):
    p = plants.make_plant(f"gain_x{g:g}")
    assert p.model.B == pytest.approx(g * PUBLISHED.B)
    assert p.model.poles() == pytest.approx(PUBLISHED.poles())
    assert p.rest_state().depth_mm == pytest.approx(700.0)
    lo, hi = p.limits_mm
    assert lo < 700.0 < hi
    # the saturated inlet's depth lies inside the travel (the stop is no nearer)
    assert p.depth(p.model.steady_state(190.0)) >= lo - 1e-6


def test_leak_sinks_at_the_sized_rate_open_loop():
    p = plants.make_plant("leak")
    assert p.leak_mA > 0
    s = p.rest_state()
    depth = [s.depth_mm]
    for _ in range(3000):  # the valves held at the rest current: open loop
        s = p.step(s, p.rest_current_mA)
        depth.append(s.depth_mm)
    rate = np.diff(depth) / p.model.ts
    assert rate.max() == pytest.approx(plants.LEAK_SINK_MM_S, rel=1e-6)  # sinks: depth grows
    assert depth[-1] - 700.0 == pytest.approx(-1000 * PUBLISHED.dc_gain_m_per_mA * p.leak_mA)
    # with the valves closed the head sinks anyway (toward the zero-flow depth); the leak adds
    # its own sinking to that, by superposition (until the head reaches the empty stop)
    tight = BladderPlant(valve=plants.LINEAR_VALVE)
    closed, leaky, extra = tight.rest_state(), p.rest_state(), []
    for _ in range(80):  # 3.8 s: the closed plant reaches the stop after about 5 s
        closed, leaky = tight.step(closed, 0.0), p.step(leaky, 0.0)
        extra.append(leaky.depth_mm - closed.depth_mm)
    own = plants.step_response_mm(PUBLISHED, 80, u_mA=-p.leak_mA)[1:]
    assert extra == pytest.approx(list(own), abs=1e-9)
    assert closed.depth_mm < tight.limits_mm[1]


def test_nominal_is_linear_and_deadband_is_the_default_valve():
    assert plants.make_plant("nominal").valve.dead_band_mA == 0.0
    assert plants.make_plant("deadband").valve == BladderPlant().valve
    assert BladderPlant().valve.dead_band_mA == 60.0
    with pytest.raises(ValueError, match="plant: expected one of"):
        plants.make_plant("wobbly")


def test_describe_plant_is_plain_numbers():
    d = plants.describe_plant(plants.make_plant("slow_x2"))
    assert d["time_constant_s"] == pytest.approx(2 * plants.time_constant_s(PUBLISHED))
    assert all(isinstance(v, (float, list)) for v in d.values())


def test_testbed_fitted_is_the_sim_testbed_profile():
    p = plants.make_plant("testbed_fitted")
    d = plants.describe_plant(p)
    assert d["dc_gain_mm_per_mA"] > 0  # the real testbed's sign, not the published one
    assert d["rest_mm"] == 690.0 and d["rest_current_mA"] == 150.0
    assert plants.testbed_config().central.commissioning == "adapt"
    matched = plants.testbed_config(matched=True)
    assert matched.central.model == matched.sim.model and Path(matched.sim.model).is_file()


def test_reachable_is_what_the_plant_holds_in_steady_state():
    from fusion_svc.bench.plants import make_plant, reachable

    plant = make_plant("gain_x0.3")
    kw = {"u_limits_mA": (190.0, 190.0), "ts": 0.048, "band_mm": 0.5}
    r = reachable(plant, -10.0, **kw)
    assert r["reachable"] and 0 < r["headroom_mA"] < 190.0
    s = plant.rest_state()  # the plant held at that flow settles on the target
    for _ in range(3000):
        s = plant.step(s, r["steady_flow_mA"])
    assert s.depth_mm == pytest.approx(r["target_mm"], abs=1e-3)
    assert r["earliest_in_band_s"] is not None and r["earliest_in_band_s"] > 0
    # 30 mm toward the camera needs more than the inlet gives; so does 10 mm at 150 mA
    far = reachable(plant, -30.0, **kw)
    assert not far["reachable"] and far["headroom_mA"] < 0
    low = dict(kw, u_limits_mA=(190.0, 150.0))
    assert reachable(plant, -10.0, **low)["reachable"] is False
    # the leak takes flow too: the leaking plant needs more than the nominal one
    assert (
        reachable(make_plant("leak"), -10.0, **kw)["steady_flow_mA"]
        > reachable(make_plant("nominal"), -10.0, **kw)["steady_flow_mA"]
    )
