import numpy as np
import pytest

from fusion_svc.sim.plant import BladderPlant
from fusion_svc.sysid.data import detrend
from fusion_svc.sysid.hammerstein import hammerstein
from fusion_svc.sysid.run import plant_only
from fusion_svc.sysid.signals import SignalSpec, design


def test_recovers_the_sim_valve_dead_band_and_saturation_within_10_percent():
    plant = BladderPlant()  # Valve: dead band 60 mA, saturation 190 mA
    # a signal that spans the valve's range: ~18 % below the dead band, ~20 % past saturation
    u = design(
        SignalSpec(
            kind="uniform", n=5000, mean=125, amplitude=250, band_hz=1.0, seed=2, clip=(0.0, 250.0)
        )
    )
    assert np.mean(u < 60.0) > 0.1 and np.mean(u > 190.0) > 0.1
    rec = plant_only(u, plant=plant, seed=12)
    assert rec.meta["samples_at_travel_limit"] == 0
    d = detrend(rec.u, rec.y)
    m = hammerstein(d.u[:3000], d.y[:3000], 2, u_offset=d.u_offset)
    width, sat = plant.valve.dead_band_mA, plant.valve.saturation_mA
    assert abs(m.info["dead_band_mA"] - width) < 0.1 * width
    assert m.info["saturation_mA"] == pytest.approx(sat, rel=0.1) and m.info["saturation_seen"]
    assert m.info["jump"] < 0.2  # the sim valve opens straight to flow u_d (jump 0)
    lin_poles = np.sort_complex(np.linalg.eigvals(plant.model.A))
    np.testing.assert_allclose(np.sort_complex(m.poles()), lin_poles, rtol=0.01)
    # the map feeds the linear part: below the dead band and past saturation it is flat
    v = m.input_of(np.array([0.0, 30.0, 230.0, 250.0]) - d.u_offset)
    assert v[0] == v[1] and v[2] == v[3]


def test_saturation_not_seen_is_reported_at_the_largest_input():
    plant = BladderPlant()
    u = design(SignalSpec(kind="uniform", n=4000, mean=110, amplitude=70, band_hz=1.0, seed=1))
    rec = plant_only(u, plant=plant, seed=2)
    d = detrend(rec.u, rec.y)
    m = hammerstein(d.u[:2400], d.y[:2400], 2, u_offset=d.u_offset)
    assert abs(m.info["dead_band_mA"] - 60.0) < 6.0
    assert u[:2400].max() < 190.0 and not m.info["saturation_seen"]
