import json

import numpy as np
import pytest

from fusion_svc.model import PUBLISHED
from fusion_svc.sim.plant import BladderPlant, Valve
from fusion_svc.sysid.fit import fit_table
from fusion_svc.sysid.run import (
    FUSED_NOISE_MM,
    plant_only,
    predict_travel,
    replay_check,
    save_recording,
)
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
    u = design(SignalSpec(kind="uniform", n=8000, mean=127.5, amplitude=57.5, band_hz=0.5, seed=1))
    rec = plant_only(u, plant=BladderPlant(valve=Valve(dead_band_mA=60.0)), seed=0)
    r = fit_table(rec.u, rec.y, ts=0.048, orders=[2], structures=["armax"])
    m = r.rows[0].model
    true = np.sort_complex(PUBLISHED.poles())
    np.testing.assert_allclose(np.sort_complex(m.poles()), true, rtol=0.01)
    assert m.dc_gain() == pytest.approx(1000 * PUBLISHED.dc_gain_m_per_mA, rel=0.05)


@pytest.mark.slow
def test_play_on_testbed_through_the_processes(tmp_path):
    """Starts `fusion-svc up --sim --no-central`, plays 250 samples (12 s), stops and reaps the
    set; every command acts for one period (the world's true depth is the plant stepped once
    per command), no watchdog trip, the fused output follows the true depth."""
    from fusion_svc.sysid.run import play_on_testbed

    u = design(SignalSpec(kind="uniform", n=250, mean=120, amplitude=40, band_hz=0.5, seed=2))
    rec = play_on_testbed(
        u, ts=0.048, settle_s=1.0, fifo_dir=str(tmp_path / "fifo"), startup_timeout_s=45.0
    )
    m = rec.meta
    assert rec.y.shape == (250,) and np.all(np.isfinite(rec.y))
    assert 600.0 < np.mean(rec.y) < 760.0
    assert m["commands_sent"] >= 250 and m["watchdog_trips"] == 0
    assert m["late_commands"] <= 2 and m["samples_at_travel_limit"] == 0
    assert m["replay"]["best_lag"] == 0 and m["replay"]["rms_mm"] < 0.2
    assert m["y_minus_truth_std_mm"] < 3.0
    on_time = np.isclose(rec.applied[1:], u[:-1], atol=1e-9)  # applied[k] = u[k − 1]
    assert np.sum(~on_time) <= 2


def test_predict_travel_flags_a_signal_that_hits_the_stop():
    plant = BladderPlant()
    calm = predict_travel(np.full(300, 127.5), plant=plant, ts=0.048, settle_s=2.0)
    assert calm["samples_at_limit"] == 0
    assert calm["limits_mm"] == pytest.approx(list(plant.limits_mm))
    # held at 190 mA (steady depth 662.2 mm, 0.2 mm inside the stop) the step's overshoot
    # from the operating point reaches the stop
    hard = predict_travel(np.full(300, 190.0), plant=plant, ts=0.048, settle_s=2.0)
    assert hard["samples_at_limit"] > 0 and hard["min_mm"] == pytest.approx(plant.limits_mm[0])


def test_replay_check_finds_exact_match_and_a_one_step_slip():
    plant = BladderPlant()
    cmds = design(SignalSpec(kind="uniform", n=400, mean=120, amplitude=40, band_hz=0.5, seed=4))
    s, depth = plant.rest_state(), [plant.rest_state().depth_mm]
    for c in cmds:
        s = plant.step(s, float(c))
        depth.append(s.depth_mm)
    truth = np.array(depth[100:400])  # recording started after 100 commands
    ok = replay_check(cmds, 100, truth, plant=plant)
    assert ok["rms_mm"] == 0.0 and ok["best_lag"] == 0
    slipped = replay_check(cmds, 100, np.array(depth[101:401]), plant=plant)
    assert slipped["best_lag"] == 1 and slipped["rms_best_mm"] == 0.0 and slipped["rms_mm"] > 0


def test_settle_ramp_holds_the_mean_then_ramps_to_the_first_value():
    from fusion_svc.sysid.run import _settle_ramp

    r = _settle_ramp(np.array([150.0, 50.0]), ts=0.5, settle_s=4.0)
    np.testing.assert_allclose(r, [100, 100, 100, 100, 100, 350 / 3, 400 / 3, 150])
