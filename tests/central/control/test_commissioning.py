"""The start-up sign check: its verdicts, and the controller it guards on a plant of either sign."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fusion_svc.central.control.commissioning import (
    CommissionedController,
    SignCheck,
    judge,
    model_response_mm,
)
from fusion_svc.central.control.lqi import LQIController
from fusion_svc.central.control.refit import RefitController
from fusion_svc.errors import ConfigError
from fusion_svc.model import PUBLISHED
from fusion_svc.sim.plant import BladderPlant, Valve

CHECK = SignCheck(0.048)
FLIPPED = dataclasses.replace(PUBLISHED, B=-0.2 * PUBLISHED.B)  # the fitted testbed's sign


def _design(model):
    return LQIController(
        model, q_y_mm2=1.0, q_z_mm2s2=0.1, r_u_mA2=1.0, kf_q=1e-10, kf_r=2e-7,
        u_min_mA=-190.0, u_max_mA=190.0,
    )  # fmt: skip


def _test_depths(dy_mm: float, noise_mm: float, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = CHECK.n_pre + CHECK.n_bump
    ramp = np.r_[np.zeros(CHECK.n_pre), np.linspace(0.0, dy_mm, CHECK.n_bump)]
    return 700.0 + ramp + noise_mm * rng.standard_normal(n)


@pytest.mark.parametrize(
    ("dy", "model_dy", "kind"),
    [(4.0, 6.0, "agree"), (-1.5, 6.0, "contradict"), (0.2, 6.0, "inconclusive")],
    ids=["agree", "contradict", "too-small"],
)
def test_verdicts(dy: float, model_dy: float, kind: str) -> None:
    v = judge(_test_depths(dy, 0.2), model_dy, CHECK)
    assert v.kind == kind
    assert kind in v.describe()


def test_noise_makes_it_inconclusive() -> None:
    assert judge(_test_depths(-1.5, 5.0), 6.0, CHECK).kind == "inconclusive"


def test_published_model_predicts_the_head_goes_away_on_less_current() -> None:
    assert model_response_mm(PUBLISHED, CHECK) > 1.0  # less inflation: farther from the camera
    assert model_response_mm(FLIPPED, CHECK) < 0.0


def _run(plant_model, policy: str, *, seconds: float = 60.0, ref_by: float = -5.0):
    """A noise-light closed loop: the controller designed on the published model."""
    plant = BladderPlant(model=plant_model, valve=Valve(0.0, 190.0))
    ctrl = CommissionedController(
        PUBLISHED, _design, check=CHECK, policy=policy, u_rest_mA=plant.rest_current_mA
    )
    rng = np.random.default_rng(3)
    s, st, u_prev = plant.rest_state(), ctrl.initial_state(), plant.rest_current_mA
    depths, cmds = [], []
    for k in range(int(seconds / 0.048)):
        ref = plant.rest_mm + (ref_by if k * 0.048 > 15.0 else 0.0)
        out = ctrl.step(st, s.depth_mm + 0.05 * rng.standard_normal(), ref)
        st = out.state
        s = plant.step(s, u_prev)
        u_prev = out.u_mA
        depths.append(s.depth_mm)
        cmds.append(out.u_mA)
    return np.array(depths), np.array(cmds), st, plant


def test_agreeing_plant_hands_over_to_the_controller() -> None:
    d, _, st, plant = _run(PUBLISHED, "refuse")
    assert st.phase == "run" and st.verdict.kind == "agree"
    assert d[-1] == pytest.approx(plant.rest_mm - 5.0, abs=0.3)


def test_contradicting_plant_is_refused_and_the_head_stays() -> None:
    """Safety: without the check, the published design drives this plant to a stop."""
    d, u, st, plant = _run(FLIPPED, "refuse")
    assert st.phase == "refused" and st.verdict.kind == "contradict"
    n_test = CHECK.n_pre + CHECK.n_bump
    assert np.all(u[n_test:] == plant.rest_current_mA)
    assert np.max(np.abs(d - plant.rest_mm)) < 4.0  # the test's own bump, no more


def test_unguarded_controller_runs_away_on_the_contradicting_plant() -> None:
    """What the check prevents (the reason the test above exists)."""
    plant = BladderPlant(model=FLIPPED, valve=Valve(0.0, 190.0))
    ctrl = _design(PUBLISHED)
    s, st, u_prev = plant.rest_state(), ctrl.initial_state(), plant.rest_current_mA
    lo, hi = plant.limits_mm
    for _ in range(int(60 / 0.048)):
        out = ctrl.step(st, s.depth_mm, plant.rest_mm - 5.0)
        st, s, u_prev = out.state, plant.step(s, u_prev), out.u_mA
    assert abs(s.depth_mm - (plant.rest_mm - 5.0)) > 5.0


def test_adapt_redesigns_with_the_measured_sign() -> None:
    d, _, st, plant = _run(FLIPPED, "adapt", seconds=120.0)
    assert st.phase == "run" and st.verdict.kind == "contradict"
    assert st.verdict.ratio < 0
    assert d[-1] == pytest.approx(plant.rest_mm - 5.0, abs=0.3)


def test_a_lost_depth_restarts_the_test() -> None:
    ctrl = CommissionedController(PUBLISHED, _design, check=CHECK, policy="refuse", u_rest_mA=100.0)
    st = ctrl.initial_state()
    for _ in range(CHECK.n_pre + 3):
        st = ctrl.step(st, 700.0, 700.0).state
    assert len(st.y) == CHECK.n_pre + 3
    out = ctrl.step(st, None, 700.0)
    assert out.state.y == () and out.u_mA == 100.0
    assert ctrl.hold(st).y == ()


def test_bad_settings() -> None:
    with pytest.raises(ConfigError, match="bump_mA expected a number > 0, found -1"):
        SignCheck(0.048, bump_mA=-1)
    with pytest.raises(ConfigError, match="expected off or one of refuse, adapt, found 'guess'"):
        CommissionedController(PUBLISHED, _design, check=CHECK, policy="guess", u_rest_mA=100.0)


def test_central_accepts_the_fitted_model_and_wraps_its_controller(monkeypatch) -> None:
    from pathlib import Path

    from fusion_svc.central.build import build_core
    from fusion_svc.config import load_config

    monkeypatch.chdir(Path(__file__).resolve().parents[3])
    cfg = load_config("config/sim-testbed.toml")
    core = build_core(cfg, model_path="config/testbed-model.toml")  # `central --model FILE`
    assert isinstance(core.controller, CommissionedController)
    assert core.controller.dy_model_mm < 0  # the fitted model: less current, head closer
    plain = build_core(load_config(None))
    # commissioning is off by default: the default lqi, refitting its gain on each move
    assert isinstance(plain.controller, RefitController)
    assert isinstance(plain.controller.nominal, LQIController)


def test_the_beam_is_held_while_the_check_moves_the_head_and_after_a_refusal() -> None:
    """Safety: the sign check moves the head on purpose; no beam while it does, nor after it
    refused the model (nothing tracks then). Once a controller runs, the hold is its own."""
    ctrl = CommissionedController(PUBLISHED, _design, check=CHECK, policy="refuse", u_rest_mA=100)
    st = ctrl.initial_state()
    assert "sign check" in ctrl.beam_hold_reason(st)
    _, _, refused, _ = _run(FLIPPED, "refuse")
    assert "refused the model" in ctrl.beam_hold_reason(refused)
    _, _, running, _ = _run(PUBLISHED, "refuse")
    assert running.phase == "run" and ctrl.beam_hold_reason(running) == ""


def test_the_core_holds_the_beam_with_code_commissioning_during_the_check(
    track, monkeypatch
) -> None:
    from pathlib import Path

    from fusion_svc.central.build import build_core
    from fusion_svc.config import load_config

    monkeypatch.chdir(Path(__file__).resolve().parents[3])
    core = build_core(load_config("config/sim-testbed.toml"))
    core.position = None  # the position gate would hold first (its own test); this is the check's
    ticks = []
    for k in range(40):
        t = 10.0 + 0.048 * k
        for s in ("xbox360", "kinect_v2"):
            core.add(track(s, t - 0.01, (690.0, 0.0), seq=k))
        ticks.append(core.tick(t))
    tracking = [t for t in ticks if t.mode == "track"]
    assert tracking and all(t.beam_hold for t in tracking)
    assert tracking[-1].code == "commissioning" and "sign check" in tracking[-1].reason
