"""Refit: the gain fitted on a move, the rules that keep a fit out, the re-planned move."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fusion_svc.central.control.lqi import LQIController
from fusion_svc.central.control.refit import (
    GainFit,
    RefitController,
    RefitSettings,
    fit_gain,
    judge_fit,
    judge_speed,
    speed_wrong,
)
from fusion_svc.central.control.trajectory import Trajectory
from fusion_svc.errors import ConfigError
from fusion_svc.model import PUBLISHED, LinearModel, output_mm, slowed

TS = PUBLISHED.ts
TRAJ = Trajectory(v_max_mm_s=3.3, a_max_mm_s2=3.3)


def _scaled(gain: float) -> LinearModel:
    return dataclasses.replace(PUBLISHED, B=np.asarray(PUBLISHED.B) * gain)


def _design(model: LinearModel, gain: float = 1.0) -> LQIController:
    # central's default weights (config_central.py), r_u scaled as build.lqi_design does
    return LQIController(
        model, q_z_mm2s2=0.1, r_u_mA2=1.0 * abs(gain) ** 2, kf_q=1e-10, kf_r=0.2e-6
    )


def _response(plant: LinearModel, du: np.ndarray, lag: int) -> np.ndarray:
    y = output_mm(plant, du)
    return np.concatenate([np.zeros(lag), y[: y.size - lag]])


def _step_input(n: int = 208) -> np.ndarray:
    du = np.zeros(n)
    du[5:] = 20.0
    du[5:40] = 60.0  # a move's feed-forward: a burst, then the new steady current
    return du


# ------------------------------------------------------------------ the fit


def test_the_fit_recovers_the_gain_and_the_lag_through_noise():
    rng = np.random.default_rng(7)
    du = _step_input()
    y = 0.3 * _response(PUBLISHED, du, 4) + rng.normal(0.0, 0.2, du.size)
    pre_y = rng.normal(0.0, 0.2, 40)
    fit = fit_gain(PUBLISHED, pre_y, np.zeros(40), y, du, max_lag=12)
    assert fit.rho == pytest.approx(0.3, rel=0.05)
    assert abs(fit.lag - 4) <= 1
    assert fit.resid_mm < 0.3 < fit.resid_model_mm
    # the model's own move (mm): what min_move_mm judges
    assert fit.move_model_mm == pytest.approx(output_mm(PUBLISHED, du)[-1])


def test_the_fit_finds_a_plant_slower_than_the_model():
    du = _step_input()
    y = _response(slowed(PUBLISHED, 2.0), du, 2)
    alts = [(f, slowed(PUBLISHED, f)) for f in (0.5, 2.0)]
    fit = fit_gain(PUBLISHED, np.zeros(40), np.zeros(40), y, du, max_lag=12, alternatives=alts)
    assert fit.speed == 2.0 and fit.resid_speed_mm < 0.1 * fit.resid_mm


def test_the_fit_is_relative_to_the_commands_and_depth_before_the_move():
    du = _step_input()
    y = 2.0 * _response(PUBLISHED, du, 0)
    fit = fit_gain(
        PUBLISHED, np.full(40, 700.0), np.full(40, 100.0), 700.0 + y, 100.0 + du, max_lag=0
    )
    assert fit.rho == pytest.approx(2.0, rel=1e-9)


# ------------------------------------------------------------------ the rules


S = RefitSettings(TS)


def _fit(**kw) -> GainFit:
    base = dict(rho=0.3, lag=4, resid_mm=0.3, resid_model_mm=7.0, move_model_mm=-20.0)
    base.update(kw)
    return GainFit(**base)


def test_a_clear_gain_is_adopted():
    assert judge_fit(_fit(), 1.0, S) == ""
    assert judge_fit(_fit(rho=3.0), 1.0, S) == ""


@pytest.mark.parametrize(
    ("kw", "rho_now", "words"),
    [
        (dict(move_model_mm=-2.0), 1.0, "expected a move of"),
        (dict(rho=-0.5), 1.0, "gain is not positive"),
        (dict(rho=math.nan), 1.0, "gain is not positive"),
        (dict(resid_mm=1.5), 1.0, "unexplained"),
        (dict(speed=2.0, resid_speed_mm=0.1), 1.0, "speed is wrong"),
        (dict(rho=1.3), 1.0, "within 1/1.5..1.5"),
        (dict(rho=1 / 1.4), 1.0, "within 1/1.5..1.5"),
        (dict(rho=0.3), 0.3, "outside 0.1..10"),
    ],
    ids=["small-move", "negative", "nan", "residual", "speed", "near-1-up", "near-1-down", "range"],
)
def test_each_rule_keeps_a_fit_out(kw, rho_now, words):
    # each rule on its own: removing it lets this fit through (checked by removing each)
    assert words in judge_fit(_fit(**kw), rho_now, S)


def test_bad_settings_are_refused():
    for kw, words in (
        (dict(band=1.0), "band"),
        (dict(window_s=0.0), "window_s"),
        (dict(rho_min=0.5, rho_max=0.4), "rho_max"),
        (dict(speed_min=1.2), "speed_min, speed_max expected 0 < speed_min < 1 < speed_max"),
        (dict(speed_max=0.9), "speed_min, speed_max expected"),
        (dict(speed_resid_frac=0.0), "speed_resid_frac"),
    ):
        with pytest.raises(ConfigError, match=words):
            RefitSettings(TS, **kw)


# ------------------------------------------------------------------ the closed loop


def _run(
    ctrl,
    plant: LinearModel,
    *,
    n: int = 900,
    move_at: int | None = 100,
    drop=None,
    shift=None,
    hold=(),
    to_mm: float = 690.0,
    model_gain: float = 1.0,
    model_speed: float = 1.0,
    leak_mA: float = 0.0,
):
    """The controller on ``plant`` (noise-free, one period of delay), a 10 mm raise along the
    trajectory from tick ``move_at`` (None: none); ``drop``: ticks without a depth; ``shift``:
    ``f(k)``, mm added to the depth (the head's own move); ``hold``: ticks with the valves
    closed (the controller's hold, the plant's inlet at 0 mA); ``model_gain``,
    ``model_speed``: a refitting controller started on them (as a restarted central resumes
    them); ``leak_mA``: the plant's input is the command less that (a leak the model does
    not know: the head rests at 700 mm on 100 mA + the leak, the controller started there).
    Returns (head depth, u, states, beam reasons)."""
    x = np.linalg.solve(np.eye(2) - plant.A, plant.B[:, 0] * 100.0)  # at rest on 100 mA
    y0 = 700.0 - 1000.0 * float((plant.C @ x).item())

    def depth(x):
        return y0 + 1000.0 * float((plant.C @ x).item())

    u_rest = 100.0 + leak_mA
    if model_gain == 1.0 and model_speed == 1.0:
        st = ctrl.initial_state(u0_mA=u_rest)
    else:
        st = ctrl.initial_state(u0_mA=u_rest, model_gain=model_gain, model_speed=model_speed)
    traj = Trajectory(v_max_mm_s=3.3, a_max_mm_s2=3.3)
    from fusion_svc.central.control.trajectory import TrajectoryState

    ts_ = TrajectoryState(700.0)
    u_prev, ds, us, states, why = u_rest, [], [], [], []
    for k in range(n):
        if move_at is not None and k >= move_at:
            ts_ = traj.step(ts_, to_mm, TS)
        head = depth(x) + (0.0 if shift is None else shift(k))
        y = None if drop is not None and k in drop else head
        if k in hold:
            st, u = ctrl.hold(st), 0.0
        else:
            out = ctrl.step(st, y, ts_.r_mm)
            st, u = out.state, out.u_mA
        x = plant.A @ x + plant.B[:, 0] * (u_prev - leak_mA)
        u_prev = u
        ds.append(depth(x) + (0.0 if shift is None else shift(k + 1)))
        us.append(u)
        states.append(st)
        why.append(ctrl.beam_hold_reason(st))
    return np.array(ds), np.array(us), states, why


def _refit(**kw):
    lines: list[str] = []
    ctrl = RefitController(
        PUBLISHED, _design, trajectory=TRAJ, settings=RefitSettings(TS, **kw), report=lines.append
    )
    return ctrl, lines


def test_a_weak_plant_is_refitted_and_the_head_reaches_the_set_point_sooner():
    plant = _scaled(0.3)
    ctrl, lines = _refit()
    d, u, states, why = _run(ctrl, plant)
    assert states[-1].rho == pytest.approx(0.3, rel=0.1), lines
    assert any("adopted" in line for line in lines)
    # the re-planned move holds the beam while it runs, then lets go
    assert any(w.startswith("refit:") for w in why) and why[-1] == ""
    # the refitted controller takes the move on from where the plant is (its feed-forward
    # along the re-planned rest of the move): the command steps no more than the move's own
    # start made it step, and less than a fresh move on that model does
    k = next(i for i, s in enumerate(states) if s.rho != 1.0)
    assert np.abs(np.diff(u[k:])).max() <= 1.05 * np.abs(np.diff(u[:k])).max()
    _, u_fresh, _, _ = _run(_design(_scaled(0.3), 0.3), plant)
    assert np.abs(np.diff(u[k:])).max() < np.abs(np.diff(u_fresh)).max()
    # the plain lqi on the same plant is still short of the set-point at the end
    plain, _, _, _ = _run(_design(PUBLISHED), plant)
    assert abs(d[-100:].mean() - 690.0) < 0.1 < abs(plain[-100:].mean() - 690.0)


def _last_off_s(d: np.ndarray, to_mm: float = 690.0, move_at: int = 100) -> float:
    """Seconds after the move began at which the head was last more than 0.1 mm off."""
    off = np.flatnonzero(np.abs(d - to_mm) > 0.1)
    return (int(off[-1]) - move_at) * TS if off.size else 0.0


@pytest.mark.parametrize(
    "plant, leak_mA",
    [(slowed(PUBLISHED, 2.0), 0.0), (_scaled(3.0), 0.0), (_scaled(0.3), 10.0)],
    ids=["slow_x2", "gain_x3", "gain_x0.3_leak"],
)
def test_a_takeover_steers_the_fitted_model_on_from_where_the_plant_is(plant, leak_mA):
    """The controller designed on the fitted model takes the move on from the plant's state
    by that model, its motion included: its reference model starts there, the re-planned
    rest of the move from that depth and rate, and its integrator at what the plant needed
    at rest beyond the model (here a leak). Checked by removing each: started bumplessly (the
    reference model at rest, the integrator where the command does not jump) the head was
    last 0.1 mm off 48.6 s (slow), 18.5 s (strong) after the move; with the integrator at 0
    on the leaking plant, 34.9 s; the plan from the depth at rest, the command steps below."""
    ctrl, lines = _refit()
    d, u, states, _ = _run(ctrl, plant, n=1200, leak_mA=leak_mA)
    k = next(i for i, s in enumerate(states) if s.rho != 1.0 or s.speed != 1.0)
    assert _last_off_s(d) < 16.0, lines
    # from the plant's rate, the command steps no more than at the move's own start (from
    # the depth at rest it jumped by 390 mA on the slow plant, 64 mA on the leaking one)
    du = np.abs(np.diff(u))
    assert du[k:].max() <= 1.05 * du[:k].max()


@pytest.mark.parametrize("plant", [_scaled(0.3), _scaled(3.0)], ids=["gain_x0.3", "gain_x3"])
def test_a_hold_right_after_a_takeover_plans_again_from_where_the_plant_is(plant):
    """Found in review: valves held on the ticks right after an adoption, before the new
    controller's first step, moved the plant on while its plan and reference model stayed
    at the takeover's state, and the feed-forward asked to close the drift in one period
    (the command at ±1000 mA). The plan now starts again at rest at the held plant's depth
    (checked by removing it, and the reference model's start with it)."""
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, plant, n=320)
    k = next(i for i, s in enumerate(states) if s.rho != 1.0)  # the tick of the adoption
    ctrl, lines = _refit()
    d, u, states, _ = _run(ctrl, plant, n=1200, hold=tuple(range(k + 1, k + 6)))
    after = k + 6
    st = states[after - 1]
    b = st.controller.base
    assert st.plan.v_mm_s == 0.0
    assert st.plan.r_mm == pytest.approx(b.y0_mm + 1000.0 * float((b.C @ st.inner.x_start).item()))
    assert np.abs(u[after:]).max() < 300.0  # the limits here are ±1000 mA
    assert abs(u[after] - u[k]) < 20.0
    assert abs(d[-100:].mean() - 690.0) < 0.1


def _hold_in_plan(plant: LinearModel, n_hold: int):
    """A refitting controller on ``plant`` with the valves held for ``n_hold`` ticks from 20
    ticks after its adoption (the re-planned move under way): (the adoption's tick, the held
    ticks, the depths, the states, the refit's notes)."""
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, plant, n=400)
    k = next(i for i, s in enumerate(states) if s.rho != 1.0 or s.speed != 1.0)
    hold = tuple(range(k + 20, k + 20 + n_hold))
    ctrl, lines = _refit()
    d, _, states, _ = _run(ctrl, plant, n=1400, hold=hold)
    return k, hold, d, states, lines


@pytest.mark.parametrize(
    "plant", [_scaled(0.3), slowed(PUBLISHED, 2.0)], ids=["gain_x0.3", "slow_x2"]
)
def test_a_hold_while_a_plan_runs_plans_again_at_rest_from_where_the_plant_is(plant):
    """A hold of the valves in the middle of the re-planned move (the adopted controller
    running): the plan starts again at rest at the held plant's depth by its model, as a
    takeover's does, and the head still comes to the set-point. Left as it was (checked by
    removing it), the plan went on from where the hold found it while the plant sank."""
    k, hold, d, states, lines = _hold_in_plan(plant, 20)
    assert states[k + 19].plan is not None and states[k + 19].plan.v_mm_s != 0.0  # under way
    st = states[hold[-1]]
    b = st.controller.base
    assert st.plan.v_mm_s == 0.0
    assert st.plan.r_mm == pytest.approx(b.y0_mm + 1000.0 * float((b.C @ st.inner.x_pred).item()))
    assert abs(st.plan.r_mm - d[hold[-1]]) < 1.0  # the model's depth is the plant's
    assert abs(d[-100:].mean() - 690.0) < 0.1, lines


def test_a_short_hold_while_a_plan_runs_lets_the_plan_go_on():
    """A hold of three ticks in the middle of the re-planned move: the plan waits and goes on
    (restarted at rest, a head moving along it overshoots: the core's and lqi's rule, found
    in review); fails if the plan restarts after any hold."""
    k, hold, d, states, lines = _hold_in_plan(_scaled(0.3), 3)
    was, now = states[k + 19].plan, states[hold[-1]].plan
    assert was is not None and was.v_mm_s != 0.0
    assert now == was  # waited where it was
    assert abs(d[-100:].mean() - 690.0) < 0.1, lines


def test_a_takeover_needs_the_plants_state():
    with pytest.raises(ValueError, match="needs the plant's state"):
        _design(PUBLISHED).initial_state(bias_mA=5.0)


def test_a_model_no_controller_can_be_designed_for_is_not_adopted():
    """A design that fails (a Riccati solver that does not converge: a ValueError) keeps the
    controller in charge, says so, and the loop goes on (checked by removing the guard: the
    run raises)."""

    def design(model: LinearModel, gain: float = 1.0) -> LQIController:
        if not np.allclose(model.C, PUBLISHED.C):
            raise ValueError("the Riccati solver failed")
        return _design(model, gain)

    lines: list[str] = []
    ctrl = RefitController(
        PUBLISHED, design, trajectory=TRAJ, settings=RefitSettings(TS), report=lines.append
    )
    d, _, states, _ = _run(ctrl, _scaled(0.3))
    assert states[-1].rho == 1.0 and states[-1].fits == 1
    assert any("no controller could be designed" in line for line in lines), lines
    assert any("not adopted (no controller for it)" in line for line in lines)
    assert not any("adopted, gain" in line for line in lines)
    assert np.all(np.isfinite(d))
    # the same guard on the switch after a takeover: the takeover's controller stays
    st = dataclasses.replace(states[-1], interim=True, rho=0.3)
    assert ctrl._settled_design(st).controller is st.controller


def test_the_model_plant_is_not_refitted():
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, PUBLISHED)
    assert states[-1].rho == 1.0 and states[-1].fits == 1
    assert "within 1/1.5..1.5" in lines[0]


def test_a_slow_plant_is_not_taken_for_a_weak_one():
    # safety: adopting the ~0.5 such a plant's fit gives makes its loop unstable; with the
    # speed fitted it is taken for what it is, slower (its gain left as it is)
    ctrl, lines = _refit(fit_speed=False)
    _, _, states, _ = _run(ctrl, slowed(PUBLISHED, 2.0))
    assert states[-1].rho == 1.0 and states[-1].fits == 1, lines
    assert "kept" in lines[0] and states[-1].speed == 1.0
    ctrl, lines = _refit()
    _, _, states, why = _run(ctrl, slowed(PUBLISHED, 2.0))
    st = states[-1]
    assert st.rho == 1.0 and st.speed == 2.0, lines
    assert "2× its time constants fit" in lines[0] and "adopted, gain ×1.00, speed ×2" in lines[0]
    # the move under way is taken over on that model (a faster loop: the price of current
    # as for a gain of 1/2) and re-planned; the next move gets that model's own loop
    assert np.allclose(st.controller.base.A, slowed(PUBLISHED, 2.0).A)
    assert st.interim and st.controller.weights["r_u_mA2"] == pytest.approx(0.25)
    assert any(w.startswith("refit: a move planned") for w in why)
    out = ctrl.step(st, 690.0, 690.5)  # the reference starts a move
    assert not out.state.interim
    assert out.state.controller.weights["r_u_mA2"] == pytest.approx(1.0)
    assert abs(out.u_mA - st.u_last) < 5.0  # bumpless


def test_a_later_move_on_a_slower_model_follows_limits_it_can_follow():
    """With a speed adopted, the reference's moves (3.3 mm/s here) are followed at half the
    rate and a quarter of the acceleration: the valves can drive that model along them. The
    same controller tracking the reference as it comes overshoots (checked by removing the
    follower: the head then overshoots by more than 1 mm)."""
    plant = slowed(PUBLISHED, 2.0)
    ctrl, lines = _refit()
    d, u, states, why = _run(ctrl, plant, model_speed=2.0, n=1200)
    plan_r = [st.plan.r_mm for st in states if st.plan is not None]
    assert len(plan_r) > 100  # it followed
    rate = np.diff(plan_r) / TS
    assert np.abs(rate).max() <= 3.3 / 2 + 1e-9
    # acceleration ÷ speed² (the last step snaps onto the target, as any trajectory's does)
    assert np.abs(np.diff(rate))[:-1].max() / TS <= 3.3 / 4 + 1e-6
    assert states[-1].fits == 1  # the followed move was recorded and fitted as any other
    assert any(w.startswith("refit: a move planned") for w in why) and why[-1] == ""
    assert np.max(690.0 - d) < 0.5  # overshoot past the raise's 690 mm
    assert abs(d[-100:].mean() - 690.0) < 0.1
    assert not any("adopted" in line for line in lines)  # its own fit agrees


def test_a_speed_is_adopted_only_where_the_model_fails_and_that_one_explains():
    slow = dict(resid_mm=1.6, rho=0.55, speed=2.0, resid_speed_mm=0.3, rho_speed=1.02)
    slow |= dict(move_speed_mm=-10.0, move_model_mm=-10.0)
    assert judge_speed(_fit(**slow), 1.0, 1.0, S) == ""
    assert speed_wrong(_fit(**slow), S)
    for kw, speed_now, words in (
        (dict(resid_mm=0.4, resid_speed_mm=0.3), 1.0, "own speed explains the move too"),
        (dict(move_speed_mm=-2.0), 1.0, "that model expected a move of"),
        (dict(rho_speed=-1.0), 1.0, "gain is not positive"),
        (dict(resid_mm=4.0, resid_speed_mm=2.5), 1.0, "that model leaves"),
        (dict(), 2.8, "the speed ×5.60 outside 0.25..4"),
        (dict(rho_speed=12.0), 1.0, "the gain ×12.00 outside 0.1..10"),
    ):
        # each rule on its own (checked by removing each)
        assert words in judge_speed(_fit(**(slow | kw)), 1.0, speed_now, S), kw


def test_a_missing_depth_during_the_move_spoils_the_fit():
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, _scaled(0.3), drop={300})
    assert states[-1].rho == 1.0 and "missing" in lines[0]


def test_a_followed_move_after_a_hold_starts_from_the_reference_after_it():
    """A hold forgets the reference before it (``r_last``): the core plans its trajectory
    again from the fused depth after a long hold, and a slower model's follower starts from
    that, not from where the reference was before the hold (checked by keeping ``r_last``
    through the hold: the follower then starts 3 mm back, at 700 mm)."""
    ctrl, _ = _refit()
    st = ctrl.initial_state(u0_mA=100.0, model_speed=2.0)  # a slower model: moves followed
    for _ in range(30):
        st = ctrl.step(st, 700.0, 700.0).state
    for _ in range(15):
        st = ctrl.hold(st)
    st = ctrl.step(st, 700.0, 697.0).state  # the re-planned reference after the hold
    assert st.plan is None and st.r_last == 697.0
    st = ctrl.step(st, 700.0, 696.9).state  # it moves on: followed from 697 mm
    assert st.plan is not None and abs(st.plan.r_mm - 697.0) < 0.01


def test_a_hold_drops_the_move_being_recorded():
    ctrl, _ = _refit()
    _, _, states, _ = _run(ctrl, _scaled(0.3), n=200)
    assert states[-1].win is not None
    held = ctrl.hold(states[-1])
    assert held.win is None and held.pre == ()


# ------------------------------------------------------------------ the head's own shift


def _step_shift(k: int) -> float:
    return 0.0 if k < 200 else min(3.0, 3.0 * (k - 200) / 6)  # 3 mm in 0.3 s at tick 200


def test_a_sudden_shift_at_rest_is_corrected_along_a_plan():
    ctrl, lines = _refit(shift_mm=1.5)
    d, _, states, why = _run(ctrl, PUBLISHED, n=700, move_at=None, shift=_step_shift)
    # the error when it was taken: the shift less what the integrator had corrected by then
    assert states[-1].shifts == 1 and 2.7 < states[-1].offset_mm < 3.0, lines
    assert any(w.startswith("refit:") for w in why[200:260])  # the beam held while it corrects
    six_s = 200 + round(6.0 / TS)
    assert np.all(np.abs(d[six_s:] - 700.0) < 0.5)
    # without it (the default) the integrator alone is still far off 6 s later
    plain, _ = _refit()
    d0, _, states0, _ = _run(plain, PUBLISHED, n=700, move_at=None, shift=_step_shift)
    assert states0[-1].shifts == 0 and abs(d0[six_s] - 700.0) > 1.0


def test_a_slow_drift_is_left_to_the_integrator():
    ctrl, _ = _refit(shift_mm=1.5)
    # 3 mm over 7 s: the error passes 1.5 mm, but not within 0.75 s of being under 0.5
    drift = lambda k: 0.0 if k < 200 else min(3.0, 3.0 * (k - 200) / 150)  # noqa: E731
    d, _, states, _ = _run(ctrl, PUBLISHED, n=900, move_at=None, shift=drift)
    assert np.max(d - 700.0) > 1.6 and states[-1].shifts == 0


def test_no_shift_is_taken_while_the_model_did_not_explain_the_last_move():
    # safety: on a plant the model does not describe, its own error passes for a shift (with
    # the speed not fitted: fitted, that model explains the move, and is trusted)
    _, _, fitted, _ = _run(_refit(shift_mm=1.5)[0], slowed(PUBLISHED, 2.0), n=700)
    assert fitted[-1].speed == 2.0 and fitted[-1].trusted is True
    ctrl, _ = _refit(shift_mm=1.5, fit_speed=False)
    _, _, states, _ = _run(ctrl, slowed(PUBLISHED, 2.0), n=700)
    assert states[-1].trusted is False
    st = states[-1]
    for k in range(300):  # a sudden 3 mm departure at rest now
        st = ctrl.step(st, 693.0 if k > 50 else 690.0, 690.0).state
    assert st.shifts == 0
    # the same departure with a trusted model is taken
    st = dataclasses.replace(states[-1], trusted=True, steady=0, errs=())
    for k in range(300):
        st = ctrl.step(st, 693.0 if k > 50 else 690.0, 690.0).state
    assert st.shifts >= 1


def test_a_move_that_does_not_start_from_rest_is_not_fitted():
    # the reference moving on from one tick to the next: never still for pre_s before a move
    ctrl, lines = _refit()
    st = ctrl.initial_state(u0_mA=100.0)
    for k in range(600):
        st = ctrl.step(st, 700.0 - 0.01 * k, 700.0 - 0.01 * (k + 1)).state
    assert st.win is None and st.fits == 0 and lines == []


def test_the_other_speeds_are_made_at_start_up_not_in_a_tick(monkeypatch):
    # making them first imports scipy's matrix logarithm (most of a second): at a move's fit
    # that stalled central's loop long enough for the cameras' frames to go stale (seen in a
    # demo); the fit must use the models made when the controller was built
    from fusion_svc.central.control import refit

    ctrl, lines = _refit()
    assert [f for f, _ in ctrl.alternatives] == list(RefitSettings(TS).speeds)

    def refuse(*a, **k):
        raise AssertionError("slowed() called during a tick")

    monkeypatch.setattr(refit, "slowed", refuse)
    _, _, states, _ = _run(ctrl, _scaled(0.3))
    assert states[-1].rho != 1.0, lines


def test_a_move_while_the_head_recovers_from_a_hold_is_not_fitted():
    # found in review: the valves closed for 0.6 s drop the head a few mm; a move made while
    # it recovers, the reference having been still, passed for a plant of another gain
    # (×0.36 adopted on the model's own plant, and the next 10 mm move overshot by 10 mm)
    ctrl, lines = _refit()
    hold = set(range(110, 123))  # 0.6 s of closed valves, the move 4.3 s after
    _, _, states, _ = _run(ctrl, PUBLISHED, n=800, move_at=213, hold=hold)
    assert states[-1].rho == 1.0 and states[-1].fits == 0, lines
    # the same move without the hold is fitted (and kept: the model's own plant)
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, PUBLISHED, n=800, move_at=213)
    assert states[-1].fits == 1 and "within" in lines[0]


def test_a_move_right_after_a_re_planned_one_is_not_fitted():
    # the plan moves the bladder: the pre window of a move that follows it is not at rest
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, _scaled(0.3), n=700)
    k = max(i for i, s in enumerate(states) if s.plan is not None) + 1  # the plan's end
    st = states[k]
    for j in range(300):  # a new set-point 1 s after the plan ended
        ref = 690.0 if j < 21 else 685.0
        st = ctrl.step(st, 690.0, ref).state
    assert st.fits == states[k].fits and st.win is None, lines


def test_the_error_left_after_a_move_is_not_taken_for_a_shift():
    # found in review: the shift test compared the first errors after a move's window with
    # those recorded before the move; a plant within the band (no refit) then "moved by itself"
    for gain in (0.7, 0.8, 1.3):
        ctrl, lines = _refit(shift_mm=1.5)
        _, _, states, _ = _run(ctrl, _scaled(gain), n=900, to_mm=680.0)
        assert states[-1].shifts == 0, (gain, lines)


def test_a_hold_before_the_first_step_moves_a_known_start_state_on():
    # found in review: lqi's hold kept a start state unchanged before its first measurement
    ctrl = _design(PUBLISHED)
    x0 = ctrl.base.target(690.0)[0]
    st = ctrl.hold(ctrl.initial_state(u0_mA=120.0, x0=x0))
    b = ctrl.base
    assert np.allclose(st.x_start, b.A @ x0 + b.B[:, 0] * (-b.u_offset_mA))
    # the command to start from is kept, as a started controller's integrator holds (found in
    # review: started from 0 mA after a hold on the tick after a refit, the integrator began
    # a whole rest current short, and the head sank some 37 mm further on a 3× plant)
    assert st.u0_mA == 120.0 and st.x_pred is None


def test_a_re_plan_holds_the_beam_with_its_own_code(track):
    from fusion_svc.central.build import build_core
    from fusion_svc.central.control.trajectory import TrajectoryState
    from fusion_svc.config import load_config

    core = build_core(load_config(None))
    core.position = None  # the position gate holds first on its own rules; this is the plan's
    ticks = []
    for k in range(40):
        t = 10.0 + 0.048 * k
        for s in ("xbox360", "kinect_v2"):
            core.add(track(s, t - 0.01, (700.0, 0.0), seq=k))
        if k == 30:  # a re-plan under way (as after a refit)
            core.control_state = dataclasses.replace(
                core.control_state, plan=TrajectoryState(695.0)
            )
        ticks.append(core.tick(t))
    assert not ticks[29].beam_hold
    assert ticks[31].beam_hold and ticks[31].code == "refit"
    assert ticks[31].reason.startswith("refit: a move planned on the fitted model")


def test_a_resumed_gain_makes_the_first_move_as_a_refitted_one():
    """A central restarted after a refit starts on the adopted gain (the state file): its
    first move on the weak plant reaches the set-point as a move after the refit does, with
    no refit of its own; started on the model's gain it is still short at the end."""
    plant = _scaled(0.3)
    ctrl, lines = _refit()
    d, _, states, _ = _run(ctrl, plant, model_gain=0.3)
    assert states[0].rho == 0.3 and states[-1].rho == pytest.approx(0.3, rel=0.1), lines
    assert not any("adopted" in line for line in lines)  # its own fit agreed: within the band
    plain, _, _, _ = _run(_refit()[0], plant, move_at=100, n=400)
    resumed = d[:400]
    # 14 s after the move began the resumed controller is within 0.5 mm, the fresh one not
    # (its refit came at 10 s, and its re-planned rest of the move is still on its way)
    assert abs(resumed[-1] - 690.0) < 0.5 < abs(plain[-1] - 690.0)


def test_a_gain_out_of_range_is_not_resumed():
    ctrl, _ = _refit()
    for bad in (0.05, 20.0, math.nan):
        with pytest.raises(ValueError, match=r"a model gain of .*, outside 0.1..10"):
            ctrl.initial_state(u0_mA=100.0, model_gain=bad)
        with pytest.raises(ValueError, match=r"a model speed of .*, outside 0.25..4"):
            ctrl.initial_state(u0_mA=100.0, model_speed=bad * 0.25)
    assert ctrl.initial_state(u0_mA=100.0).controller is ctrl.nominal


def test_a_takeover_on_a_stronger_plant_gets_that_plants_own_loop():
    """A gain adopted mid-move on a 3× plant: the controller that takes over is the adopted
    model's own (the price of current × ρ², the nominal closed loop), and the next move keeps
    it. Before the takeover started from the plant's state, it kept the weights (a faster
    loop, to undo the overshoot under way) until the next move; from the plant's state the
    own loop settled the bench's ``gain_x3`` sooner (decisions §4f)."""
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, _scaled(3.0))
    st = states[-1]
    rho = st.rho
    assert rho == pytest.approx(3.0, rel=0.1) and not st.interim, lines
    assert st.controller.weights["r_u_mA2"] == pytest.approx(rho**2)
    out = ctrl.step(st, 690.0, 690.5)  # the reference starts a move
    assert out.state.controller is st.controller


def _fitted(monkeypatch, fit: GainFit):
    """The refit's fit replaced by ``fit`` (the wiring of its verdict, not the fit itself)."""
    import fusion_svc.central.control.refit as refit_module

    monkeypatch.setattr(refit_module, "fit_gain", lambda *a, **k: fit)


def test_the_speed_verdict_decides_what_is_adopted(monkeypatch):
    """The speed path's wiring: a speed fitting better on a move the model explains is not
    taken (the rule that kept noise out of gain_x0.3's next move), one on a move it does not
    explain is, with its gain where that is clearly not 1; only an adopted model is trusted
    for the head's own shift (each checked by removing it)."""
    base = dict(rho=0.55, lag=4, resid_model_mm=7.0, move_model_mm=-10.0, speed=2.0)
    base |= dict(resid_speed_mm=0.3, move_speed_mm=-10.0)
    _fitted(monkeypatch, GainFit(resid_mm=0.4, rho_speed=1.0, **base))  # explained: 7 %
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, PUBLISHED, n=400)
    assert (states[-1].rho, states[-1].speed) == (1.0, 1.0)
    assert "own speed explains the move too" in lines[0] and not states[-1].trusted
    _fitted(monkeypatch, GainFit(resid_mm=1.6, rho_speed=2.0, **base))  # not explained
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, PUBLISHED, n=400)
    assert (states[-1].rho, states[-1].speed) == (2.0, 2.0), lines
    assert states[-1].trusted
    _fitted(monkeypatch, GainFit(resid_mm=1.6, rho_speed=1.2, **base))  # its gain near 1
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, PUBLISHED, n=400)
    assert (states[-1].rho, states[-1].speed) == (1.0, 2.0), lines


def test_the_other_speeds_are_relative_to_the_adopted_one():
    ctrl, _ = _refit()
    st = ctrl.initial_state(u0_mA=100.0, model_speed=2.0, model_gain=0.5)
    for (f, alt), f0 in zip(ctrl._alternatives(st), ctrl.s.speeds, strict=True):
        assert f == f0
        assert np.allclose(alt.A, slowed(PUBLISHED, 2.0 * f).A)
        assert np.allclose(alt.C, PUBLISHED.C * 0.5)


def test_the_switch_waits_for_a_move_from_rest():
    """Found in review: a move right after a takeover's re-plan, the command still moving,
    switched the loop and its integrator absorbed the difference (the head 16 mm off). The
    switch now waits for a move from rest; taken then it carries the estimate over and
    needs no depth on its first tick (checked by removing the wait)."""
    ctrl, lines = _refit()
    _, _, states, _ = _run(ctrl, slowed(PUBLISHED, 2.0), n=1200)
    k = next(i for i, s in enumerate(states) if s.interim)
    end = next(i for i in range(k, len(states)) if states[i].plan is None)
    early = ctrl.step(states[end + 2], 690.0, 690.5)  # the set-point moves at once
    assert early.state.interim  # not switched: not at rest yet
    st = states[-1]
    switched = ctrl._settled_design(st)
    assert np.allclose(switched.inner.x_start, st.inner.x_pred)  # the estimate carried over
    out = ctrl.step(switched, None, 690.0)  # no depth on the tick of the switch
    assert abs(out.u_mA - st.u_last) < 5.0
