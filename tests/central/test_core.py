"""One control tick without I/O: gate → fuse → LQG → command values."""

from __future__ import annotations

import pytest

from fusion_svc.central.control.lqg import LQGController
from fusion_svc.central.control.reference import Reference
from fusion_svc.central.core import CentralCore
from fusion_svc.central.fusion.naive import NaiveFuser
from fusion_svc.central.gate.cusum import CusumDisagreement
from fusion_svc.central.gate.health import SafetyMonitor


def _core(ref=None, disagreement=None):
    return CentralCore(
        fuser=NaiveFuser(sigma_a2=2000.0),
        safety=SafetyMonitor(timeout_s=0.5),
        controller=LQGController(),
        reference=Reference(ref),
        disagreement=disagreement or CusumDisagreement(),
    )


def test_hold_before_any_frame():
    t = _core().tick(10.0)
    assert (t.mode, t.beam_hold, t.u_mA, t.ref_mm, t.est_mm) == ("hold", True, 0.0, 0.0, 0.0)
    assert t.t_capture == 10.0


def test_tracks_with_fresh_frames_then_holds_on_timeout(track):
    c = _core()
    c.add(track("xbox360", 9.98, (700.0, 0.0)))
    c.add(track("kinect_v2", 9.99, (700.0, 0.0)))
    t = c.tick(10.0)
    assert (t.mode, t.beam_hold) == ("track", False)
    assert t.ref_mm == pytest.approx(700.0) and t.est_mm == pytest.approx(700.0)
    assert t.u_mA == pytest.approx(100.0, abs=1e-6)  # the operating point's current
    assert t.t_capture == 9.98
    t = c.tick(10.6)
    assert (t.mode, t.beam_hold, t.u_mA) == ("hold", True, 0.0)
    assert t.ref_mm == pytest.approx(700.0) and t.est_mm == pytest.approx(700.0)


def test_disagreeing_cameras_set_beam_hold(track):
    c = _core()
    P = ((6.4, 10.9), (10.9, 38.1))
    for k in range(6):
        t0 = 10.0 + 0.048 * k
        c.add(track("xbox360", t0 - 0.01, (700.0, 0.0), P, z=700.0, R=70.0, seq=k))
        c.add(track("kinect_v2", t0 - 0.01, (712.0, 0.0), P, z=712.0, seq=k))
        t = c.tick(t0)
    # declared R (no innovations yet): v = 130 mm² per tick, LLR +(5·12 − 12.5)/130 = 0.37
    # per tick is not enough in 6 ticks; the statistic grows, the flag is not yet up
    assert t.mode == "track" and not t.beam_hold
    assert c.last_disagreement == pytest.approx(6 * (5 * 12 - 12.5) / 130.0)
    for k in range(6, 40):
        t0 = 10.0 + 0.048 * k
        c.add(track("xbox360", t0 - 0.01, (700.0, 0.0), P, z=700.0, R=70.0, seq=k))
        c.add(track("kinect_v2", t0 - 0.01, (712.0, 0.0), P, z=712.0, seq=k))
        t = c.tick(t0)
    assert t.mode == "track" and t.beam_hold and "cameras disagree" in t.reason
    assert "kinect_v2 − xbox360 ≈ +12.0 mm" in t.reason  # sensors in sorted order


def test_the_window_test_holds_the_beam_without_naming_a_camera(track):
    from fusion_svc.central.gate.window import WindowDisagreement

    c = _core(disagreement=WindowDisagreement(window_s=1.0, level_mm=4.0))
    P = ((6.4, 10.9), (10.9, 38.1))
    c.add(track("xbox360", 9.99, (700.0, 0.0), P, z=700.0, R=70.0, seq=0))
    c.add(track("kinect_v2", 9.99, (700.0, 0.0), P, z=700.0, seq=0))
    t = c.tick(10.0)  # the window is not full: not compared yet, so held
    assert t.beam_hold and "not compared yet" in t.reason
    assert c.last_disagreement is None and c.last_cross is None
    for k in range(1, 40):
        t0 = 10.0 + 0.048 * k
        c.add(track("xbox360", t0 - 0.01, (700.0, 0.0), P, z=700.0, R=70.0, seq=k))
        c.add(track("kinect_v2", t0 - 0.01, (706.0, 0.0), P, z=706.0, seq=k))
        t = c.tick(t0)
    assert t.mode == "track" and t.beam_hold
    assert "kinect_v2 − xbox360 ≈ +6.0 mm, window mean difference, mm: 6.0 (limit 4.0)" in t.reason
    assert c.shifted.name is None  # no camera named: both stay in the fusion


class _Blames:
    """A disagreement test that names ``suspect`` from tick ``after`` on."""

    a, b = "kinect_v2", "xbox360"
    name, label = "stand-in", "CUSUM"

    def __init__(self, suspect, after, until=10**9):
        self.suspect, self.after, self.until, self.n = suspect, after, until, 0

    def add(self, frame):
        pass

    def reset(self):
        pass

    def update(self, t):
        from fusion_svc.central.gate.base import Disagreement

        self.n += 1
        on = self.after < self.n <= self.until
        return Disagreement(3.0, 10.0, on, 5.0, 12.0 if on else 0.0, self.suspect if on else None)


def _ticks(c, track, n):
    """``n`` ticks with fresh frames: the Xbox reading 705 mm, the v2 700 mm."""
    ticks = []
    for k in range(n):
        t0 = 10.0 + 0.048 * k
        c.add(track("xbox360", t0 - 0.01, (705.0, 0.0), seq=k))
        c.add(track("kinect_v2", t0 - 0.01, (700.0, 0.0), seq=k))
        ticks.append(c.tick(t0))
    return ticks


def test_a_named_camera_leaves_the_fusion_while_flagged(track):
    ticks = _ticks(_core(disagreement=_Blames("xbox360", after=1)), track, 3)
    first, later = ticks[0], ticks[-1]
    assert set(first.estimate.sensors) == {"xbox360", "kinect_v2"} and not first.beam_hold
    assert later.estimate.sensors == ("kinect_v2",) and later.est_mm == pytest.approx(700.0)
    assert later.beam_hold and "xbox360 shifted (cross test 12.0)" in later.reason


def test_the_shifted_camera_alone_is_not_trusted(track):
    c = _core(disagreement=_Blames("xbox360", after=0))
    assert _ticks(c, track, 1)[0].estimate.sensors == ("kinect_v2",)
    c.add(track("xbox360", 10.59, (705.0, 0.0), seq=1))  # kinect_v2 falls silent
    t = c.tick(10.6)
    assert (t.mode, t.beam_hold, t.u_mA) == ("hold", True, 0.0)
    assert "no trusted sensor: xbox360 was found shifted" in t.reason


def test_a_shifted_camera_stays_out_after_the_flag_until_agreement(track):
    # named on the first tick; the test is quiet again from the second, 0.14 s before the last
    later = _ticks(_core(disagreement=_Blames("xbox360", after=0, until=1)), track, 4)[-1]
    assert later.beam_hold and later.estimate.sensors == ("kinect_v2",)
    assert "xbox360 was found shifted: out of the fusion until the cameras agree" in later.reason


def test_agreement_before_an_outage_of_both_cameras_does_not_count_after_it(track):
    """The named camera must be seen agreeing for ``clear_s`` after the cameras come back:
    the time they agreed before both fell silent does not count."""
    c = _core(disagreement=_Blames("xbox360", after=0, until=1))
    ticks = _ticks(c, track, 80)  # named at once, then quiet for 3.8 s
    assert ticks[-1].estimate.sensors == ("kinect_v2",)
    t_last = 10.0 + 0.048 * 79
    assert c.tick(t_last + 3.0).mode == "hold"  # both silent for 3 s
    back = []
    for k in range(3):
        t0 = t_last + 3.5 + 0.048 * k
        c.add(track("xbox360", t0 - 0.01, (705.0, 0.0), seq=100 + k))
        c.add(track("kinect_v2", t0 - 0.01, (700.0, 0.0), seq=100 + k))
        back.append(c.tick(t0))
    assert all(t.estimate.sensors == ("kinect_v2",) for t in back)
    assert all(t.beam_hold for t in back)


def _raise_with_estop(track, n: int, held: range = range(0), sink_mm: float = 0.0):
    """``lqi`` through build_core, the set-point stepping 10 mm up at 1 s, ``n`` ticks on the
    grid with both cameras at the head's depth (700 mm); during ``held`` central's e-stop
    holds the valves and the head sinks by ``sink_mm`` a tick. Returns (config, ticks)."""
    from fusion_svc.central.build import build_core
    from fusion_svc.config import Config

    cfg = Config()
    c = build_core(cfg, controller="lqi", ref_script="1:-10")
    P = ((1.0, 0.0), (0.0, 1.0))
    depth, ticks = 700.0, []
    for k in range(n):
        t0 = 10.0 + 0.048 * k
        if k in held:
            depth += sink_mm
        for s in ("xbox360", "kinect_v2"):
            c.add(track(s, t0 - 0.01, (depth, 0.0), P, z=depth, seq=k))
        ticks.append(c.hold_for(t0, "estop", "test") if k in held else c.tick(t0))
    return cfg, ticks


def test_lqi_tracks_the_trajectory_and_the_position_gate_holds_the_beam(track):
    """Through build_core: ``lqi`` moves along the trajectory toward a set-point step while
    the beam is held for settling; a head off the set-point holds it for position."""
    _, ticks = _raise_with_estop(track, 60)
    assert all(t.mode == "track" for t in ticks)
    moving = [t for t in ticks if t.t >= 11.0]
    assert moving[0].ref_mm == pytest.approx(690.0)  # the set-point steps...
    assert moving[0].track_mm > 689.0 and moving[-1].track_mm < moving[0].track_mm  # ...tracked
    assert all(t.beam_hold and t.reason.startswith("settling") for t in moving)
    assert ticks[0].beam_hold and ticks[0].reason.startswith("startup")


def test_late_ticks_move_the_trajectory_by_the_grid_not_by_their_own_spacing(track):
    """A tick that runs late (central waits for a frame) moves the trajectory by the grid's
    period: ``lqi``'s feed-forward inverts the plant over exactly one period, so irregular
    reference steps made its command alternate between the valve limits (seen in the demo).
    Fails when the core moves the trajectory by the ticks' own spacing."""
    from fusion_svc.central.build import build_core
    from fusion_svc.config import Config

    def run(late_s: float) -> tuple[list[float], list[float]]:
        c = build_core(Config(), controller="lqi", ref_script="1:-10")
        P = ((1.0, 0.0), (0.0, 1.0))
        refs, us = [], []
        for k in range(80):
            grid = 10.0 + 0.048 * k
            t = grid + (late_s if k % 2 else 0.0)  # every other tick late
            for s in ("xbox360", "kinect_v2"):
                c.add(track(s, t - 0.005, (700.0, 0.0), P, z=700.0, seq=k))
            tick = c.tick(t, t_grid=grid)
            refs.append(tick.track_mm)
            us.append(tick.u_mA)
        start = next(i for i in range(1, 80) if refs[i] != refs[i - 1])  # the move's start
        return [b - a for a, b in zip(refs[start - 1 :], refs[start:], strict=False)], us

    on_time, u_on_time = run(0.0)
    late, u_late = run(0.018)
    assert late[:30] == pytest.approx(on_time[:30], abs=1e-9)  # the same trajectory
    du = [abs(b - a) for a, b in zip(u_late[20:60], u_late[21:61], strict=True)]
    assert max(du) < 30.0  # no alternation between the valve limits


def test_an_unknown_controller_is_refused():
    from fusion_svc.central.build import build_core
    from fusion_svc.config import Config
    from fusion_svc.errors import ConfigError

    with pytest.raises(ConfigError, match="controller: expected one of paper-lqg, lqi"):
        build_core(Config(), controller="pid")


def test_set_setpoint_moves_the_reference_along_the_trajectory_and_a_refusal_changes_nothing(
    track,
):
    """Through build_core (the limits of the defaults: the sim's travel, 20 mm steps): an
    accepted set-point is the ticks' ``ref_mm`` at once and ``lqi``'s trajectory moves to it;
    a refused one leaves both as they were."""
    from fusion_svc.central.build import build_core
    from fusion_svc.config import Config
    from fusion_svc.errors import SetpointRefused

    c = build_core(Config(), controller="lqi")
    P = ((1.0, 0.0), (0.0, 1.0))

    def tick(k):
        t0 = 10.0 + 0.048 * k
        for s in ("xbox360", "kinect_v2"):
            c.add(track(s, t0 - 0.01, (700.0, 0.0), P, z=700.0, seq=k))
        return c.tick(t0)

    with pytest.raises(SetpointRefused, match="no set-point yet"):
        c.set_setpoint(9.0, by_mm=-5.0)  # no fused depth yet, no --ref-mm
    first = [tick(k) for k in range(5)]
    assert all(t.ref_mm == pytest.approx(700.0) for t in first)
    assert c.set_setpoint(10.3, ref_mm=695.0) == 695.0
    moving = [tick(k) for k in range(7, 30)]
    assert all(t.ref_mm == 695.0 for t in moving)
    assert 695.0 < moving[0].track_mm < 700.0 and moving[-1].track_mm < moving[0].track_mm
    assert moving[0].beam_hold and moving[0].reason.startswith("settling")
    with pytest.raises(
        SetpointRefused, match="645 mm is outside .*, and moves -50.0 mm .*largest step, 20 mm"
    ):
        c.set_setpoint(11.5, by_mm=-50.0)
    with pytest.raises(SetpointRefused, match="outside the bladder's travel"):
        c.set_setpoint(11.5, ref_mm=70.0)
    after = tick(30)
    assert after.ref_mm == 695.0 and after.track_mm <= moving[-1].track_mm


def test_an_implausible_fused_estimate_holds_instead_of_commanding(track):
    """Two cameras at 700 mm with P = 0 (the wire now refuses such tracks; a direct caller
    may not): covariance intersection fused them to ~502 mm and central commanded it. The
    core holds, naming why, and sends no command for such a depth."""
    from fusion_svc.central.fusion.ci import CovarianceIntersectionFuser

    c = CentralCore(
        fuser=CovarianceIntersectionFuser(sigma_a2=2000.0),
        safety=SafetyMonitor(timeout_s=0.5),
        controller=LQGController(),
        reference=Reference(700.0),
        disagreement=None,
    )
    zero = ((0.0, 0.0), (0.0, 0.0))
    c.add(track("xbox360", 9.99, (700.0, 0.0), zero))
    c.add(track("kinect_v2", 9.99, (700.0, 0.0), zero))
    t = c.tick(10.0)
    assert (t.mode, t.beam_hold, t.u_mA) == ("hold", True, 0.0)
    assert "implausible" in t.reason or "fusion failed" in t.reason


def test_each_hold_carries_its_code_for_the_beam_pipe(track):
    """The beam frame's reason comes from the tick: no camera, disagreement, the position
    gate's startup, the e-stop's hold_for; a tick that does not hold the beam has none."""
    from fusion_svc.central.core import HOLD_CODES
    from fusion_svc.central.gate.position import PositionGate

    c = _core()
    t = c.tick(10.0)
    assert (t.beam_hold, t.code) == (True, "no_camera")
    c.add(track("xbox360", 9.98, (700.0, 0.0)))
    c.add(track("kinect_v2", 9.99, (700.0, 0.0)))
    t = c.tick(10.0)
    assert (t.beam_hold, t.code) == (False, "")
    c.position = PositionGate(tolerance_mm=1.0, z=2.0, settle_s=1.0)
    c.add(track("xbox360", 10.03, (700.0, 0.0), seq=1))
    c.add(track("kinect_v2", 10.04, (700.0, 0.0), seq=1))
    t = c.tick(10.05)
    assert (t.beam_hold, t.code) == (True, "startup")
    e = c.hold_for(10.1, "estop", "e-stop (hold) by someone")
    assert (e.mode, e.beam_hold, e.u_mA, e.code) == ("hold", True, 0.0, "estop")
    assert e.reason == "e-stop (hold) by someone"
    assert {"no_camera", "startup"} <= set(HOLD_CODES)


def test_after_a_hold_the_trajectory_starts_again_at_rest_from_the_fused_depth(track):
    """An e-stop in the middle of a move, the head sinking with the valves closed: the first
    tick after it tracks the fused depth, and the trajectory goes on from there at its own
    rate. Without the re-plan the trajectory went on from where the hold had left it, and the
    e-stop's ticks (which do not move the grid) made its first step one of the whole hold: the
    reference jumped toward the set-point."""
    # 1.4 s of e-stop, the head sinking by 0.2 mm a tick
    cfg, ticks = _raise_with_estop(track, 120, range(40, 70), sink_mm=0.2)
    before, after = ticks[39], ticks[70]
    assert before.mode == "track" and 690.0 < before.track_mm < 699.0  # the move under way
    assert after.mode == "track"
    assert after.track_mm == pytest.approx(after.est_mm)  # from the fused depth
    assert after.est_mm > before.track_mm + 4.0  # ... which had sunk
    steps = [abs(b.track_mm - a.track_mm) for a, b in zip(ticks[70:], ticks[71:], strict=False)]
    assert max(steps) <= cfg.central.ref_rate_mm_s * 0.048 + 1e-9  # at the trajectory's rate
    assert ticks[-1].track_mm < after.track_mm  # toward the set-point again


def test_after_a_short_hold_the_trajectory_goes_on_where_it_waited(track):
    """An e-stop of three ticks in the middle of a move: the trajectory is not planned again
    (a head moving along it, restarted at rest, overshot by some 4 mm: found in review), and
    it waited during the hold: its first step after is one period's, not the whole hold's
    (the e-stop's ticks used not to move the grid: the reference jumped)."""
    from fusion_svc.central.control.trajectory import REPLAN_HOLD_TICKS

    n_hold = 3
    assert n_hold < REPLAN_HOLD_TICKS
    cfg, ticks = _raise_with_estop(track, 60, range(40, 40 + n_hold))
    before, after = ticks[39], ticks[40 + n_hold]
    assert 690.0 < before.track_mm < 699.0  # the move under way
    assert after.mode == "track"
    step = before.track_mm - after.track_mm
    assert 0.0 < step <= cfg.central.ref_rate_mm_s * 0.048 + 1e-9  # one period's step on
    assert abs(after.track_mm - after.est_mm) > 1.0  # from the plan, not the fused depth
