"""LQI: integral action removes what the feed-forward gets wrong; anti-windup; bumpless start."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.control.lqg import LQGController
from fusion_svc.central.control.lqi import LQIController
from fusion_svc.errors import ConfigError
from fusion_svc.model import PUBLISHED, LinearModel
from fusion_svc.sim.plant import BladderPlant, Valve

LINEAR = Valve(dead_band_mA=0.0, saturation_mA=1000.0)


def _close(ctrl, *, gain=1.0, leak_mA=0.0, ref=695.0, n=1500, valve=LINEAR):
    """The controller on the simulated bladder (plant gain × ``gain``, a constant flow
    ``leak_mA`` added to the valve's), noise-free, one period of delay; (depth, u, state)."""
    m = (
        PUBLISHED
        if gain == 1.0
        else LinearModel(
            A=PUBLISHED.A,
            B=np.asarray(PUBLISHED.B) * gain,
            C=PUBLISHED.C,
            D=PUBLISHED.D,
            ts=PUBLISHED.ts,
        )
    )
    plant = BladderPlant(model=m, valve=valve, travel_mm=200.0)
    s, st, u_prev = plant.rest_state(), ctrl.initial_state(), 100.0
    depth, us = [], []
    for _ in range(n):
        out = ctrl.step(st, s.depth_mm, ref)
        st = out.state
        x = plant.model.A @ s.x + plant.model.B[:, 0] * (plant.valve.effective(u_prev) + leak_mA)
        s = type(s)(x=x, depth_mm=plant.depth(x), u_eff_mA=u_prev)
        depth.append(s.depth_mm)
        us.append(out.u_mA)
        u_prev = out.u_mA
    return np.array(depth), np.array(us), st


@pytest.mark.parametrize(
    ("gain", "leak"), [(1.0, -20.0), (0.3, 0.0), (3.0, 0.0)], ids=["leak", "gain_x0.3", "gain_x3"]
)
def test_integral_action_removes_a_wrong_gain_or_a_leak(gain, leak):
    d, _, _ = _close(LQIController(), gain=gain, leak_mA=leak)
    assert abs(d[-200:].mean() - 695.0) < 0.01
    # the published LQG, tracking by feed-forward, keeps an offset on the same plant
    d_lqg, _, _ = _close(LQGController(), gain=gain, leak_mA=leak)
    assert abs(d_lqg[-200:].mean() - 695.0) > 1.0


def test_anti_windup_bounds_the_integrator_while_the_command_is_clipped():
    # a reference the valves cannot reach with at most 110 mA: the command sits at the limit
    ctrl = LQIController(u_max_mA=110.0, u_min_mA=-110.0)
    _, u, st = _close(ctrl, ref=680.0, n=400)
    assert np.all(u[-100:] == 110.0)
    z_300 = st.z_ms
    _, _, st2 = _close(ctrl, ref=680.0, n=1200)
    # the integrator held: 800 more clipped ticks did not move it (without the condition it
    # grows by Ts·error each tick: ~0.8 ms·m more)
    assert st2.z_ms == pytest.approx(z_300, abs=1e-9)


def test_the_first_step_is_bumpless():
    ctrl = LQIController()
    st = ctrl.initial_state(u0_mA=123.0)
    assert ctrl.step(st, 700.0, 700.0).u_mA == pytest.approx(123.0)
    # no known current: the model's steady state of that depth
    out = ctrl.step(ctrl.initial_state(), 700.0, 700.0)
    assert out.u_mA == pytest.approx(100.0, abs=0.5)
    with pytest.raises(ValueError, match="needs a measurement"):
        ctrl.step(ctrl.initial_state(), None, 700.0)


def test_the_rate_limit_holds_and_bad_weights_are_refused():
    ctrl = LQIController(du_max_mA_s=100.0)
    _, u, _ = _close(ctrl, ref=690.0, n=300)
    assert np.max(np.abs(np.diff(u))) <= 100.0 * 0.048 + 1e-9
    with pytest.raises(ConfigError, match="q_z_mm2s2"):
        LQIController(q_z_mm2s2=0.0)
    with pytest.raises(ConfigError, match="du_max_mA_s"):
        LQIController(du_max_mA_s=-1.0)


def _configured(**kw):
    """``lqi`` with the configuration's weights and estimator (the slow one of the defaults)."""
    from fusion_svc.config import load_config

    c = load_config(None).central
    return LQIController(
        q_y_mm2=c.lqi_q_y_mm2,
        q_z_mm2s2=c.lqi_q_z_mm2s2,
        r_u_mA2=c.lqi_r_u_mA2,
        kf_q=c.lqi_kf_q_mm2 * 1e-6,
        kf_r=c.lqi_kf_r_mm2 * 1e-6,
        **kw,
    )


def test_integrating_the_measurement_is_offset_free_where_the_estimate_is_not():
    # plant gain 0.3x the model's, the configured (slow) estimator, 288 s: the integrator of
    # the fused depth's error leaves nothing; one of the estimate's error leaves what the
    # estimator attributes to the model (its steady state blends measurement and model)
    d, _, _ = _close(_configured(), gain=0.3, n=6000)
    assert abs(d[-200:].mean() - 695.0) < 0.005
    d_est, _, _ = _close(_configured(integrate="estimate"), gain=0.3, n=6000)
    assert abs(d_est[-200:].mean() - 695.0) > 0.05


def test_without_a_measurement_the_measured_integrator_holds():
    ctrl = _configured()
    st = ctrl.step(ctrl.initial_state(u0_mA=100.0), 700.0, 695.0).state
    st = ctrl.step(st, 699.0, 695.0).state
    held = ctrl.step(st, None, 695.0).state
    assert held.z_ms == st.z_ms
    assert ctrl.step(st, 699.0, 695.0).state.z_ms != st.z_ms


def test_the_feed_forward_weight_blends_the_reference_model_and_the_steady_state():
    # the same state and measurement: the command is linear in the weight
    us = {}
    for a in (0.0, 0.5, 1.0):
        ctrl = _configured(ff_weight=a)
        st = ctrl.step(ctrl.initial_state(u0_mA=100.0), 700.0, 700.0).state
        us[a] = ctrl.step(st, 700.0, 699.99).u_mA  # a small move: no limit is hit
    assert us[1.0] != pytest.approx(us[0.0])
    assert us[0.5] == pytest.approx(0.5 * (us[0.0] + us[1.0]))


def test_bad_integrate_and_feed_forward_weight_are_refused():
    d = LQIController(integrate="estimate", ff_weight=0.5).describe()
    assert (d["integrate"], d["ff_weight"]) == ("estimate", 0.5)
    assert LQIController().describe()["integrate"] == "measured"
    with pytest.raises(ConfigError, match="integrate expected one of measured, estimate"):
        LQIController(integrate="model")
    with pytest.raises(ConfigError, match="ff_weight expected 0..1"):
        LQIController(ff_weight=1.5)


def _raise_with_hold(ctrl, hold: range, *, n: int = 800):
    """A 10 mm raise from 700 mm along central's trajectory (from tick 20) on the simulated
    bladder, noise-free, one period of delay; during ``hold`` the valves are closed (the
    controller's hold: an e-stop, the cameras lost), and after a long one the trajectory
    starts again at rest from the head's depth, as the core plans it (``CentralCore._track``;
    after a short one it goes on where it waited). Returns the depths and the commands."""
    from fusion_svc.central.control.trajectory import (
        REPLAN_HOLD_TICKS,
        Trajectory,
        TrajectoryState,
    )

    plant = BladderPlant(model=PUBLISHED, valve=LINEAR, travel_mm=200.0)
    traj = Trajectory(v_max_mm_s=3.3, a_max_mm_s2=3.3)
    s, st, u_prev = plant.rest_state(), ctrl.initial_state(), 100.0
    plan = TrajectoryState(700.0)
    depth, us = [], []
    for k in range(n):
        if k in hold:
            st, u = ctrl.hold(st), 0.0
        else:
            if k - 1 in hold and len(hold) >= REPLAN_HOLD_TICKS:
                plan = TrajectoryState(s.depth_mm)
            elif k >= 20:
                plan = traj.step(plan, 690.0, ctrl.ts)
            out = ctrl.step(st, s.depth_mm, plan.r_mm)
            st, u = out.state, out.u_mA
        x = plant.model.A @ s.x + plant.model.B[:, 0] * plant.valve.effective(u_prev)
        s = type(s)(x=x, depth_mm=plant.depth(x), u_eff_mA=u_prev)
        depth.append(s.depth_mm)
        us.append(u)
        u_prev = u
    return np.array(depth), np.array(us)


def test_after_a_hold_the_reference_model_starts_again_where_the_head_is():
    """A hold of the valves 1 s into a 10 mm raise (the head sinks with the valves closed):
    the reference model starts again at rest at the re-planned trajectory, and the head comes
    to the set-point without swinging far past it. Left where the hold found it (the reference
    model at the old plan's state), the feed-forward steered the model on along the old plan
    while the head had sunk: both valves at their limits in turn and the head some 10 mm past
    the set-point (in the bench's loop with the cameras' noise); fails without the re-start."""
    d, u = _raise_with_hold(_configured(), range(41, 62))
    k_end = 62
    assert d[k_end] > 695.0  # the head sank during the hold
    assert d[k_end:].min() > 690.0 - 3.0  # not far past the set-point on the way back
    assert abs(d[-1] - 690.0) < 0.2  # and there in the end
    assert u[k_end:].min() > 0.0  # the outlet is not opened to chase the old plan


def test_after_a_short_hold_the_reference_model_goes_on_with_the_plan():
    """A hold of a few ticks in the middle of the raise: the plan goes on where it waited, and
    so does the reference model; the head keeps its small overshoot. Started at rest after
    any hold (found in review), a head moving along the plan overshot by some 3 mm after one
    held tick; fails if the reference model restarts after a short hold."""
    for n in (1, 3):
        d, u = _raise_with_hold(_configured(), range(41, 41 + n))
        assert d.min() > 690.0 - (0.1 + 0.25 * n), n  # about 0.2 mm a held tick
        assert abs(d[-1] - 690.0) < 0.2
