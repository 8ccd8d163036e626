"""The closed-loop harness: central's core, the simulated trackers, the valves and a plant."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench import closed_loop
from fusion_svc.bench.closed_loop import CAMERA_LEAD_S, OutputShift, run_closed_loop
from fusion_svc.bench.plants import make_plant
from fusion_svc.config import load_config
from fusion_svc.errors import ConfigError

CFG = load_config(None)


@pytest.fixture(scope="module")
def raise10():
    """paper-lqg on the nominal (linear) plant: a 10 mm raise at 10 s, 40 s."""
    return run_closed_loop(
        CFG,
        make_plant("nominal"),
        controller="paper-lqg",
        ref_script="10:-10",
        seed=7,
        duration_s=40.0,
    )


def test_the_loop_closes_a_raise_moves_the_head_toward_the_camera(raise10):
    tr = raise10
    assert tr.t[0] == pytest.approx(CAMERA_LEAD_S) and tr.t_ref0 == pytest.approx(CAMERA_LEAD_S)
    assert tr.t.size == int(round(40.0 / CFG.central.ts_s))
    before = tr.t < tr.t_ref0 + 10.0
    assert np.all(tr.ref_mm[before] == pytest.approx(700.0))
    assert tr.ref_mm[-1] == pytest.approx(690.0)
    assert np.abs(tr.true_mm[before] - 700.0).max() < 0.5  # at rest at the set-point
    assert tr.true_mm[-1] == pytest.approx(690.0, abs=1.0)  # ~10 mm closer to the camera
    assert np.all(np.isin(tr.mode, ("track", "hold")))
    # the fused depth follows the true one: the cameras see the plant
    assert np.abs(tr.est_mm - tr.true_mm)[tr.t > 5.0].mean() < 1.5


def test_the_plant_steps_with_the_previous_ticks_command(raise10):
    """One period of computation delay: x(k+1) = step(x(k), c(k−1)), c(−1) = the rest
    current; the command passed the valve mapping (paper-lqg here stays inside 0..190 mA)."""
    tr, plant = raise10, make_plant("nominal")
    s, c_prev, depth = plant.rest_state(), plant.rest_current_mA, []
    for c in tr.u_mA:
        depth.append(s.depth_mm)
        s, c_prev = plant.step(s, c_prev), c
    assert np.array(depth) == pytest.approx(tr.plant_mm, abs=1e-9)
    assert np.all((tr.u_mA >= -190.0) & (tr.u_mA <= 190.0))
    held = np.array([m == "hold" for m in tr.mode])
    assert np.all(tr.u_mA[held] == 0.0)


def test_same_seed_same_run_other_seed_other_noise():
    def run(seed):
        return run_closed_loop(
            CFG, make_plant("nominal"), controller="paper-lqg", seed=seed, duration_s=3.0
        )

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a.est_mm, b.est_mm) and np.array_equal(a.u_mA, b.u_mA)
    assert not np.array_equal(a.est_mm, c.est_mm)


def test_output_shift_ramps_and_persists():
    f = OutputShift(at_s=15.0, amp_mm=3.0, ramp_s=0.3)
    assert [f(t) for t in (0.0, 15.0, 15.15, 15.3, 100.0)] == pytest.approx(
        [0.0, 0.0, 1.5, 3.0, 3.0]
    )
    assert OutputShift(at_s=1.0, amp_mm=-2.0, ramp_s=0.0)(1.001) == -2.0


def test_patient_shift_appears_in_the_true_depth_and_the_cameras_see_it():
    shift = OutputShift(at_s=CAMERA_LEAD_S + 4.0, amp_mm=3.0)
    tr = run_closed_loop(
        CFG,
        make_plant("nominal"),
        controller="paper-lqg",
        seed=2,
        duration_s=8.0,
        disturbance=shift,
    )
    assert tr.true_mm - tr.plant_mm == pytest.approx([shift(t) for t in tr.t], abs=1e-9)
    late = tr.t > shift.at_s + 2.0
    assert (tr.true_mm[late] - tr.ref_mm[late]).min() > 2.5  # the shift persists
    assert np.mean(tr.est_mm[late] - tr.plant_mm[late]) == pytest.approx(3.0, abs=1.0)


def test_check_controller_refuses_an_unknown_name():
    closed_loop.check_controller(CFG, "paper-lqg")
    with pytest.raises(ConfigError, match="controller"):
        closed_loop.check_controller(CFG, "pid")
