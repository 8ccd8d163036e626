"""Numbers on the wire are typed: msgpack's ``true``/``false`` are not numbers, and an integer
field (``v``, ``seq``, ``face``) takes no float (Python's ``bool`` is an ``int`` and ``1.0 == 1``,
so a check by value or by ``isinstance(v, int)`` alone lets both through)."""

import msgpack
import pytest

from fusion_svc import wire
from fusion_svc.errors import FrameError
from fusion_svc.wire import FrameDecoder

_COMMON = {"v": 1, "src": "x", "seq": 3, "t_send": 10.0}
#: one valid map per frame type
VALID = {
    "track": _COMMON
    | {
        "type": "track",
        "sensor": "xbox360",
        "t_capture": 9.9,
        "x": [700.0, -1.0],
        "P": [[4.0, 0.5], [0.5, 9.0]],
        "z": 701.0,
        "R": 70.0,
        "K": [0.3, 0.8],
        "state": "tracking",
        "face": [100, 120, 80, 80],
        "fps": 30.0,
        "detector": "cpu",
    },
    "command": _COMMON
    | {
        "type": "command",
        "t_capture": 9.9,
        "u_mA": 12.0,
        "mode": "track",
        "beam_hold": False,
        "ref_mm": 690.0,
        "est_mm": 700.0,
    },
    "setpoint": _COMMON | {"type": "setpoint", "ref_mm": 690.0},
    "setpoint_by": _COMMON | {"type": "setpoint", "by_mm": -2.0},
    "beam": _COMMON | {"type": "beam", "permit": True, "reason": "", "detail": ""},
    "actuator": _COMMON
    | {
        "type": "actuator",
        "state": "track",
        "inlet_mA": 12.0,
        "outlet_mA": 0.0,
        "reason": "",
        "cmd_inlet_mA": 12.0,
        "cmd_outlet_mA": 0.0,
    },
}
_INT_COMMON = ["v", "seq"]
_FLOAT_COMMON = ["t_send"]
#: per frame type: (integer fields, float fields); ``key[i]`` is element i of a list
FIELDS = {
    "track": (
        _INT_COMMON + [f"face[{i}]" for i in range(4)],
        _FLOAT_COMMON
        + ["t_capture", "x[0]", "x[1]", "P[0][0]", "P[1][1]", "z", "R", "K[0]", "K[1]", "fps"],
    ),
    "command": (_INT_COMMON, _FLOAT_COMMON + ["t_capture", "u_mA", "ref_mm", "est_mm"]),
    "setpoint": (_INT_COMMON, _FLOAT_COMMON + ["ref_mm"]),
    "setpoint_by": (_INT_COMMON, _FLOAT_COMMON + ["by_mm"]),
    "beam": (_INT_COMMON, _FLOAT_COMMON),
    "actuator": (
        _INT_COMMON,
        _FLOAT_COMMON + ["inlet_mA", "outlet_mA", "cmd_inlet_mA", "cmd_outlet_mA"],
    ),
}


def _with(kind: str, path: str, value) -> dict:
    """The valid map of ``kind`` with the field at ``path`` (``P[0][0]``) set to ``value``."""
    m = {k: (list(map(list, v)) if k == "P" else list(v)) if isinstance(v, list) else v
         for k, v in VALID[kind].items()}  # fmt: skip
    key, *idx = path.replace("]", "").split("[")
    if not idx:
        m[key] = value
        return m
    box = m[key]
    for i in idx[:-1]:
        box = box[int(i)]
    box[int(idx[-1])] = value
    return m


def _decoded(m: dict) -> tuple[list, FrameDecoder]:
    dec = FrameDecoder()
    dec.feed(msgpack.packb(m, use_bin_type=True))
    return list(dec.iter_frames()), dec


@pytest.mark.parametrize("kind", sorted(VALID))
def test_the_valid_maps_are_accepted(kind):
    got, dec = _decoded(VALID[kind])
    assert len(got) == 1 and dec.rejected == 0, dec.last_error


_BOOL_CASES = [
    (kind, path, b)
    for kind, (ints, floats) in FIELDS.items()
    for path in ints + floats
    for b in (True, False)
]


@pytest.mark.parametrize(
    "kind,path,value", _BOOL_CASES, ids=[f"{k}-{p}-{b}" for k, p, b in _BOOL_CASES]
)
def test_a_bool_in_a_numeric_field_is_refused_and_counted(kind, path, value):
    m = _with(kind, path, value)
    with pytest.raises(FrameError, match=rf"{path.split('[')[0]}.*expected .*found {value}"):
        wire.from_map(m)
    got, dec = _decoded(m)
    assert got == [] and dec.rejected == 1 and dec.frames == 0
    assert f"found {value} (bool)" in dec.last_error


_FLOAT_IN_INT = [
    (kind, path, f) for kind, (ints, _) in FIELDS.items() for path in ints for f in (1.0, 1.5)
]


@pytest.mark.parametrize(
    "kind,path,value", _FLOAT_IN_INT, ids=[f"{k}-{p}-{f}" for k, p, f in _FLOAT_IN_INT]
)
def test_a_float_in_an_integer_field_is_refused_and_counted(kind, path, value):
    m = _with(kind, path, value)
    with pytest.raises(FrameError, match=rf"{path.split('[')[0]}.*expected .*int.*found {value}"):
        wire.from_map(m)
    got, dec = _decoded(m)
    assert got == [] and dec.rejected == 1
    assert f"found {value} (float)" in dec.last_error


def test_a_refused_frame_does_not_stop_the_next_one():
    dec = FrameDecoder()
    dec.feed(msgpack.packb(_with("command", "v", True)) + msgpack.packb(VALID["command"]))
    got = list(dec.iter_frames())
    assert len(got) == 1 and got[0].seq == 3 and dec.rejected == 1
