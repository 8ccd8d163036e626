import numpy as np

from fusion_svc.sim.plant import BladderPlant
from fusion_svc.sysid.data import detrend
from fusion_svc.sysid.hammerstein import hammerstein
from fusion_svc.sysid.run import plant_only
from fusion_svc.sysid.signals import SignalSpec, design


def test_recovers_the_sim_valve_dead_band_within_10_percent():
    plant = BladderPlant()  # Valve: dead band 60 mA, saturation 190 mA
    u = design(SignalSpec(kind="uniform", n=6000, mean=90, amplitude=90, band_hz=0.5, seed=3))
    rec = plant_only(u, plant=plant, seed=4)
    d = detrend(rec.u, rec.y)
    m = hammerstein(d.u[:3600], d.y[:3600], 2, u_offset=d.u_offset)
    width = plant.valve.dead_band_mA
    assert abs(m.info["dead_band_mA"] - width) < 0.1 * width
    lin_poles = np.sort_complex(np.linalg.eigvals(plant.model.A))
    np.testing.assert_allclose(np.sort_complex(m.poles()), lin_poles, rtol=0.01)
    # the map feeds the linear part: below the dead band the model input is flat
    v = m.input_of(np.array([0.0, 30.0]) - d.u_offset)
    assert v[0] == v[1]
