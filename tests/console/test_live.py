"""The live model: tap lines → series, the permit as shown, held time; bad lines counted."""

from __future__ import annotations

import math

import pytest

from fusion_svc.console.live import FRESH_S, LiveModel, permit_view

T = 1000.0


def _track(sensor: str, t: float, d: float = 700.0, var: float = 4.0) -> dict:
    return {
        "type": "track",
        "sensor": sensor,
        "t_send": t,
        "t_capture": t - 0.01,
        "x": [d, 0.0],
        "P": [[var, 0.0], [0.0, 1.0]],
        "state": "tracking",
    }


def _cmd(t: float, *, hold: bool = False, mode: str = "track") -> dict:
    return {
        "t_send": t,
        "t_capture": t - 0.05,
        "u_mA": -20.0,
        "mode": mode,
        "beam_hold": hold,
        "ref_mm": 702.0,
        "est_mm": 701.0,
    }


def test_series_from_tap_lines():
    lat, ev = [], []
    m = LiveModel(on_latency=lat.append, on_event=lambda lvl, txt: ev.append(txt))
    m.fused_std = 0.5
    m.ingest("track.xbox360", _track("xbox360", T, 705.0, 9.0), T)
    m.ingest("track.kinect_v2", _track("kinect_v2", T, 700.0), T)
    m.ingest("command", _cmd(T), T)
    m.ingest("actuator", {"t_send": T, "inlet_mA": 0.0, "outlet_mA": 20.0, "state": "track"}, T)
    m.world(T, 700.2, 0.0, 20.0)
    m.world(T, 700.2, 0.0, 20.0)  # the same plant step twice: one sample
    fresh = m.take_fresh(to_wall=1e9)
    assert fresh["xbox360"] == [[1e9 + T - 0.01], [705.0], [3.0]]
    assert fresh["cmd"] == [[1e9 + T], [702.0], [701.0], [-20.0], [0.5]]
    assert fresh["act"][2] == [20.0] and len(fresh["world"][0]) == 1
    assert m.take_fresh(0.0) == {}  # taken
    assert lat == [pytest.approx(0.05)]
    assert "mode track" in ev and any(e.startswith("actuator track") for e in ev)
    assert m.bad_lines == 0


@pytest.mark.parametrize(
    ("pipe", "line", "match"),
    [
        ("track.xbox360", {"sensor": "xbox360", "t_capture": T, "x": ["a"], "P": [[1]]}, "Value"),
        ("track.xbox360", _track("kinect_v2", T), "expected sensor"),
        ("command", _cmd(T) | {"est_mm": math.nan}, "finite"),
        ("command", {"t_send": T}, "KeyError"),
        ("beam", {"t_send": T, "permit": "yes"}, "expected a bool"),
        ("what", {}, "unknown pipe"),
    ],
    ids=["ill-typed", "wrong-sensor", "nan", "missing", "permit-not-bool", "unknown-pipe"],
)
def test_bad_lines_are_counted_never_raised(pipe, line, match):
    m = LiveModel()
    m.ingest(pipe, line, T)
    assert m.bad_lines == 1
    assert match in m.last_error
    assert all(not h for h in m.history.values())


def test_permit_view():
    beam_ok = {"t_send": T, "permit": True, "reason": ""}
    beam_hold = {"t_send": T, "permit": False, "reason": "disagree"}
    cmd = _cmd(T)
    assert permit_view(None, None, T)["permit"] is None
    assert permit_view(beam_ok, cmd, T + 0.05) == {
        "permit": True,
        "reason": "",
        "source": "beam",
        "age_s": 0.05,
    }
    v = permit_view(beam_hold, cmd, T + 0.05)
    assert v["permit"] is False and v["reason"] == "disagree" and v["source"] == "beam"
    v = permit_view(beam_hold | {"detail": "cameras 4 mm apart"}, cmd, T + 0.05)
    assert v["reason"] == "disagree: cameras 4 mm apart"
    # stale: shown held, with the reason
    v = permit_view(beam_ok, None, T + FRESH_S + 0.1)
    assert v["permit"] is False and "no beam frame" in v["reason"]
    # no beam pipe: the command's beam_hold, with central's reason from its status
    v = permit_view(None, _cmd(T, hold=True), T + 0.01, reason="position")
    assert v == {"permit": False, "reason": "position", "source": "command", "age_s": 0.01}
    assert permit_view(None, cmd, T + 0.01)["permit"] is True
    # the beam pipe went quiet long ago but commands flow: the command is shown
    assert permit_view(beam_ok, _cmd(T + 5), T + 5.01)["source"] == "command"


def test_beam_held_seconds_from_beam_frames_else_commands():
    m = LiveModel()
    for k in range(11):  # 0.5 s held at 20 Hz, then permitted
        m.ingest("beam", {"t_send": T + k * 0.05, "permit": k >= 10, "reason": ""}, T + k * 0.05)
    assert m.beam_held_s == pytest.approx(0.5)
    m2 = LiveModel()
    for k in range(5):
        m2.ingest("command", _cmd(T + k * 0.048, hold=True), T + k * 0.048)
    assert m2.beam_held_s == pytest.approx(4 * 0.048)
    m3 = LiveModel()  # a gap (the taps were closed) is not counted as held
    m3.ingest("command", _cmd(T, hold=True), T)
    m3.ingest("command", _cmd(T + 10, hold=True), T + 10)
    assert m3.beam_held_s == 0.0


def test_no_depth_yet_is_a_gap_not_zero():
    m = LiveModel()
    m.ingest("command", _cmd(T) | {"ref_mm": 0.0, "est_mm": 0.0}, T)
    assert m.take_fresh(0.0)["cmd"][1:3] == [[None], [None]]


def test_trim_and_snapshot():
    m = LiveModel(history_s=60.0)
    for k in range(100):
        m.ingest("track.kinect_v2", _track("kinect_v2", T + k), T + k)
    m.trim(T + 99)
    snap = m.snapshot(0.0)["kinect_v2"]
    assert len(snap[0]) == 60 and snap[0][0] == pytest.approx(T + 40 - 0.01)
    m.clear()
    assert m.snapshot(0.0) == {}
