"""The ``beam`` and ``actuator`` frames (central → interlock, actuator → central)."""

import msgpack
import pytest

from fusion_svc import wire
from fusion_svc.errors import FrameError
from fusion_svc.wire import ActuatorFrame, BeamFrame, FrameDecoder


def beam(**kw) -> BeamFrame:
    return BeamFrame(**(dict(src="central", seq=5, t_send=100.0, permit=True, reason="") | kw))


def actuator(**kw) -> ActuatorFrame:
    base = dict(src="actuator", seq=9, t_send=100.0, state="track", inlet_mA=120.0, outlet_mA=0.0)
    return ActuatorFrame(**(base | kw))


@pytest.mark.parametrize(
    "frame",
    [
        beam(),
        beam(permit=False, reason="actuator", detail="actuator frame 0.31 s old"),
        actuator(),
        actuator(state="fault", inlet_mA=None, outlet_mA=None, reason="myRIO link lost"),
        actuator(cmd_inlet_mA=120.0, cmd_outlet_mA=0.0),
    ],
    ids=["permit", "hold", "track", "fault-unknown", "with-commanded"],
)
def test_round_trip_one_byte_at_a_time(frame):
    data = wire.encode(frame)
    dec = FrameDecoder()
    out = []
    for b in data:
        dec.feed(bytes([b]))
        out.extend(dec)
    assert out == [frame] and dec.rejected == 0


def _map(kind: str, **kw) -> dict:
    return {"v": 1, "type": kind, "src": "x", "seq": 0, "t_send": 1.0} | kw


_A = dict(state="track", inlet_mA=1.0, outlet_mA=0.0, reason="")


@pytest.mark.parametrize(
    "m,match",
    [
        (_map("beam", permit=1, reason=""), "permit expected a bool, found 1"),
        (_map("beam", permit=True, reason="x"), "reason expected '' with a permit"),
        (_map("beam", permit=False, reason=""), "expected a hold reason code"),
        (_map("beam", permit=False, reason="No Camera"), "expected a hold reason code"),
        (_map("beam", reason=""), "missing key 'permit'"),
        (_map("beam", permit=False, reason="estop", detail=7), "detail expected a string"),
        (_map("actuator", **(_A | {"state": "dancing"})), "state expected one of"),
        (_map("actuator", **(_A | {"inlet_mA": float("nan")})), "inlet_mA expected finite"),
        (_map("actuator", **(_A | {"outlet_mA": -1.0})), "outlet_mA expected in \\[0, 1000\\]"),
        (_map("actuator", **(_A | {"inlet_mA": True})), "inlet_mA expected a number"),
        (_map("actuator", state="track", inlet_mA=1.0, reason=""), "missing key 'outlet_mA'"),
        (_map("actuator", **(_A | {"reason": "r" * 241})), "reason expected a string of at most"),
        (_map("actuator", **(_A | {"cmd_inlet_mA": 1e6})), "cmd_inlet_mA expected in"),
    ],
    ids=[
        "permit-int",
        "permit-with-reason",
        "hold-without-reason",
        "reason-not-a-code",
        "no-permit",
        "detail-not-text",
        "unknown-state",
        "nan-current",
        "negative-current",
        "bool-current",
        "no-outlet",
        "long-reason",
        "huge-commanded",
    ],
)
def test_bad_frames_rejected_with_message(m, match):
    with pytest.raises(FrameError, match=match):
        wire.from_map(m)


def test_a_bad_beam_frame_is_counted_not_raised_and_the_next_one_decoded():
    dec = FrameDecoder()
    dec.feed(msgpack.packb(_map("beam", permit=True, reason="x")) + wire.encode(beam(seq=6)))
    assert [f.seq for f in dec] == [6]
    assert dec.rejected == 1 and "with a permit" in dec.last_error


def test_unknown_keys_ignored_and_commanded_currents_optional():
    m = _map("actuator", **_A, note="hi")
    f = wire.from_map(m)
    assert isinstance(f, ActuatorFrame) and f.cmd_inlet_mA is None and f.applying


@pytest.mark.parametrize(
    "kw,applying",
    [
        ({}, True),
        ({"state": "hold"}, False),
        ({"state": "fault"}, False),
        ({"inlet_mA": None}, False),
        ({"outlet_mA": None}, False),
    ],
    ids=["track", "hold", "fault", "inlet-unknown", "outlet-unknown"],
)
def test_applying_needs_track_and_known_currents(kw, applying):
    assert actuator(**kw).applying is applying


def test_a_beam_frame_cannot_be_built_inconsistent():
    with pytest.raises(FrameError, match="with a permit"):
        BeamFrame(src="c", seq=0, t_send=1.0, permit=True, reason="estop")
