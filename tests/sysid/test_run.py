import json

import numpy as np
import pytest

from fusion_svc.model import PUBLISHED
from fusion_svc.sim.plant import BladderPlant, Valve
from fusion_svc.sysid.fit import fit_table
from fusion_svc.sysid.run import FUSED_NOISE_MM, plant_only, save_recording
from fusion_svc.sysid.signals import SignalSpec, design


def test_plant_only_records_truth_plus_noise(tmp_path):
    u = np.full(200, 100.0)
    rec = plant_only(u, noise_std_mm=0.0)
    np.testing.assert_allclose(rec.y, 700.0, atol=1e-9)  # at rest at the operating point
    noisy = plant_only(u, seed=1)
    assert np.std(noisy.y - noisy.truth) == pytest.approx(FUSED_NOISE_MM, rel=0.15)
    save_recording(tmp_path, noisy, signal_path="s.csv")
    assert np.loadtxt(tmp_path / "input.csv").size == 200
    assert json.loads((tmp_path / "meta.json").read_text())["rig"] == "plant-only"


def test_design_run_fit_recovers_poles_1pc_and_dc_gain_5pc():
    u = design(SignalSpec(kind="uniform", n=8000, mean=127.5, amplitude=57.5, band_hz=0.5,
                          seed=1))
    rec = plant_only(u, plant=BladderPlant(valve=Valve(dead_band_mA=60.0)), seed=0)
    r = fit_table(rec.u, rec.y, ts=0.048, orders=[2], structures=["armax"])
    m = r.rows[0].model
    true = np.sort_complex(PUBLISHED.poles())
    np.testing.assert_allclose(np.sort_complex(m.poles()), true, rtol=0.01)
    assert m.dc_gain() == pytest.approx(1000 * PUBLISHED.dc_gain_m_per_mA, rel=0.05)


@pytest.mark.slow
def test_play_on_testbed_through_the_processes(tmp_path):
    """Starts `fusion-svc up --sim --no-central`, plays 60 samples, stops and reaps the set."""
    from fusion_svc.sysid.run import play_on_testbed
    u = np.full(60, 120.0)
    rec = play_on_testbed(u, ts=0.048, settle_s=0.2, fifo_dir=str(tmp_path / "fifo"),
                          startup_timeout_s=45.0)
    assert rec.y.shape == (60,) and np.all(np.isfinite(rec.y))
    assert 600.0 < np.mean(rec.y) < 760.0
    assert rec.meta["commands_sent"] >= 60


def test_settle_ramp_holds_the_mean_then_ramps_to_the_first_value():
    from fusion_svc.sysid.run import _settle_ramp
    r = _settle_ramp(np.array([150.0, 50.0]), ts=0.5, settle_s=4.0)
    np.testing.assert_allclose(r, [100, 100, 100, 100, 100, 350 / 3, 400 / 3, 150])
