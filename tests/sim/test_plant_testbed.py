"""The sim plant with the model fitted to the real testbed: positive gain, its valve, its travel."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from fusion_svc.config import load_config
from fusion_svc.model import PUBLISHED, load_model, travel_range_mm
from fusion_svc.sim.plant import BladderPlant, Valve, plant_from_config

ROOT = Path(__file__).resolve().parents[2]


def test_travel_follows_the_sign_of_the_gain() -> None:
    assert travel_range_mm(
        rest_mm=700, rest_flow_mA=100, dc_gain_mm_per_mA=-0.42, travel_mm=80
    ) == pytest.approx((662.0, 742.0))
    assert travel_range_mm(
        rest_mm=690, rest_flow_mA=150, dc_gain_mm_per_mA=0.07, travel_mm=30
    ) == pytest.approx((679.5, 709.5))


def test_positive_gain_plant_rises_with_current_and_stops_at_zero_flow() -> None:
    model = dataclasses.replace(PUBLISHED, B=-0.2 * PUBLISHED.B)  # +0.084 mm/mA
    plant = BladderPlant(model=model, valve=Valve(0.0, 190.0), rest_mm=690.0, rest_current_mA=150.0)
    lo, hi = plant.limits_mm
    assert lo == pytest.approx(plant.zero_flow_mm) and hi == pytest.approx(lo + 80.0)
    s = plant.rest_state()
    assert s.depth_mm == pytest.approx(690.0)
    up = s
    for _ in range(2000):
        up = plant.step(up, 180.0)
    assert up.depth_mm == pytest.approx(690.0 + 30 * 0.42 * 0.2, abs=0.05)
    down = s
    for _ in range(2000):
        down = plant.step(down, -190.0)  # the outlet: the head sinks to the empty bladder
    assert down.depth_mm == pytest.approx(lo)


@pytest.mark.parametrize(
    ("jump", "flow"), [(0.0, 60.0), (1.0, 0.0)], ids=["opens-to-dead-band", "from-zero"]
)
def test_valve_jump(jump: float, flow: float) -> None:
    v = Valve(60.0, 190.0, jump)
    assert v.effective(59.9) == 0.0
    assert v.effective(60.0) == pytest.approx(flow)
    assert v.effective(250.0) == pytest.approx(190.0 - jump * 60.0)
    assert v.effective(-250.0) == -190.0


def test_sim_testbed_profile_builds_the_fitted_plant(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # the profile's model path is relative to the checkout
    cfg = load_config("config/sim-testbed.toml")
    plant = plant_from_config(cfg.sim)
    fitted = load_model(cfg.sim.model)
    assert plant.model.ts == pytest.approx(0.048)
    assert fitted.dc_gain_m_per_mA > 0  # the real testbed's sign
    assert plant.valve == Valve(40.0, 165.0, 0.0)
    assert plant.rest_state().depth_mm == pytest.approx(690.0)
    assert plant.limits_mm[0] == pytest.approx(690.0 - 1000 * fitted.dc_gain_m_per_mA * 150.0)
    assert plant_from_config(load_config(None).sim).model is PUBLISHED
