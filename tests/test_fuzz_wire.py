"""Hypothesis fuzzing of the pipes' streaming decoder (:class:`fusion_svc.wire.FrameDecoder`).

Three properties, each over arbitrary splits of the stream into reads:

- no exception escapes ``feed`` or iteration, whatever the bytes, and the buffer stays bounded;
- nothing invalid is accepted: a map with command frame keys, each valid or not (wrong type,
  NaN/inf, out of range, missing), is decoded into a frame exactly when an oracle written from
  DESIGN.md's frame contract (independent of ``wire.py``) says it is valid;
- a valid frame after garbage is still decoded.

By default each property runs a small number of examples (CI). ``pytest -m long
tests/test_fuzz_wire.py`` runs the same properties with 10⁵ examples each.
"""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import assume
from hypothesis import strategies as st

from fusion_svc.wire import MAX_FRAME, CommandFrame, FrameDecoder, encode
from tests.fuzzing import pair

SMALL = 500


def _tests(body, *, examples=(), **strategies):
    """The property as two tests: ``SMALL`` examples always, 10⁵ under ``-m long``."""
    return pair(body, SMALL, examples=examples, **strategies)


def _feed_in_chunks(dec: FrameDecoder, data: bytes, cuts: list[int]) -> list:
    """Feed ``data`` split at ``cuts`` (offsets), iterating after each read as a reader does."""
    out = []
    at = 0
    for cut in sorted({c % (len(data) + 1) for c in cuts}) + [len(data)]:
        dec.feed(data[at:cut])
        at = cut
        out.extend(dec.iter_frames())
        assert dec.pending <= dec.max_buffer
    return out


cuts = st.lists(st.integers(min_value=0, max_value=1 << 16), max_size=12)

# ------------------------------------------------------------------ 1: nothing escapes


def check_no_exception_escapes(chunks, small, maps):
    dec = FrameDecoder(max_buffer=512, max_frame=200) if small else FrameDecoder()
    before = (0, 0, 0)
    for c in chunks:
        dec.feed(c)
        got = list(dec.iter_maps() if maps else dec.iter_frames())
        if maps:
            assert all(isinstance(m, dict) for m in got)
        assert dec.pending <= dec.max_buffer
        now = (dec.frames, dec.rejected, dec.garbage_bytes)
        assert all(a <= b for a, b in zip(before, now, strict=True))
        before = now


test_no_exception_escapes, test_long_no_exception_escapes = _tests(
    check_no_exception_escapes,
    chunks=st.lists(st.binary(max_size=600), max_size=16),
    small=st.booleans(),
    maps=st.booleans(),
)

# ------------------------------------------------------------------ 2: nothing invalid accepted

_MISSING = object()
_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=70),
    st.binary(max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
)


_time = st.floats(min_value=0, max_value=1e12)
COMMAND_FIELDS = {
    "v": st.just(1),
    "type": st.just("command"),
    "src": st.text(min_size=1, max_size=64),
    "seq": st.integers(min_value=0, max_value=2**63 - 1),
    "t_send": _time,
    "t_capture": _time,
    "u_mA": st.floats(min_value=-1000, max_value=1000) | st.integers(-1000, 1000),
    "mode": st.sampled_from(["track", "hold", "vent"]),
    "beam_hold": st.booleans(),
    "ref_mm": st.floats(min_value=0, max_value=10_000),
    "est_mm": st.floats(min_value=0, max_value=10_000),
}


def _outside(lo, hi):
    return st.floats(max_value=lo, exclude_max=True) | st.floats(min_value=hi, exclude_min=True)


#: per field, values just outside what is valid (the boundaries a check must hold)
BAD_FIELDS = {
    "v": st.sampled_from([0, 2, "1", None, True, 1.0]),
    "type": st.sampled_from(["", "Command", "beam", 1]),  # not another frame's type
    "src": st.sampled_from(["", "x" * 65]),
    "seq": st.sampled_from([-1, 2**63, 1.0]),
    "t_send": _outside(0, 1e12),
    "t_capture": _outside(0, 1e12),
    "u_mA": _outside(-1000, 1000),
    "mode": st.text(max_size=6).filter(lambda t: t not in ("track", "hold", "vent")),
    "beam_hold": st.sampled_from([0, 1, "true", None]),
    "ref_mm": _outside(0, 10_000),
    "est_mm": _outside(0, 10_000),
}


def _number_in(v, lo, hi) -> bool:
    return (
        isinstance(v, (int, float))
        and not isinstance(v, bool)
        and math.isfinite(v)
        and lo <= v <= hi
    )


def command_is_valid(m: dict) -> bool:
    """DESIGN.md's command frame, written out independently of ``wire.py``."""
    keys = COMMAND_FIELDS.keys()
    if any(k not in m for k in keys):
        return False
    seq = m["seq"]
    return (
        # v: the schema version, the integer 1 (not true, not 1.0: both == 1 in Python)
        type(m["v"]) is int
        and m["v"] == 1
        and m["type"] == "command"
        and isinstance(m["src"], str)
        and 0 < len(m["src"]) <= 64
        and isinstance(seq, int)
        and not isinstance(seq, bool)
        and 0 <= seq <= 2**63 - 1
        and _number_in(m["t_send"], 0, 1e12)
        and _number_in(m["t_capture"], 0, 1e12)
        and _number_in(m["u_mA"], -1000, 1000)
        and m["mode"] in ("track", "hold", "vent")
        and isinstance(m["beam_hold"], bool)
        and _number_in(m["ref_mm"], 0, 10_000)
        and _number_in(m["est_mm"], 0, 10_000)
    )


@st.composite
def command_maps(draw):
    """A valid command map with 0 to 3 of its fields made junk or removed (so each check is
    met alone, not only beside other broken fields), sometimes with an unknown key."""
    m = {k: draw(v) for k, v in COMMAND_FIELDS.items()}
    n = draw(st.sampled_from([0, 1, 1, 1, 2, 3]))  # mostly one: each check met alone
    fields = st.sampled_from(sorted(COMMAND_FIELDS))
    for k in draw(st.lists(fields, min_size=n, max_size=n, unique=True)):
        v = draw(st.one_of(BAD_FIELDS[k], BAD_FIELDS[k], _junk, st.just(_MISSING)))
        if v is _MISSING:
            del m[k]
        else:
            m[k] = v
    if draw(st.booleans()):
        k = draw(st.text(min_size=1, max_size=8))
        if k not in COMMAND_FIELDS:
            m[k] = draw(_junk)  # unknown keys are ignored
    return m


def check_nothing_invalid_is_accepted(m, cuts):
    assume(m.get("type") not in ("track", "setpoint"))  # another frame, with its own rules
    data = msgpack.packb(m, use_bin_type=True)
    assume(len(data) <= MAX_FRAME)
    got = _feed_in_chunks(FrameDecoder(), data, cuts)
    if not command_is_valid(m):
        assert got == [], f"accepted an invalid command frame {m!r}"
        return
    assert len(got) == 1 and isinstance(got[0], CommandFrame)
    f = got[0]
    assert (f.src, f.seq, f.mode, f.beam_hold) == (m["src"], m["seq"], m["mode"], m["beam_hold"])
    assert (f.t_send, f.t_capture, f.u_mA, f.ref_mm, f.est_mm) == tuple(
        float(m[k]) for k in ("t_send", "t_capture", "u_mA", "ref_mm", "est_mm")
    )


_GOOD = {
    "v": 1,
    "type": "command",
    "src": "central",
    "seq": 0,
    "t_send": 0.0,
    "t_capture": 1e12,
    "u_mA": -1000.0,
    "mode": "vent",
    "beam_hold": True,
    "ref_mm": 10_000.0,
    "est_mm": 0.0,
}
#: every boundary, one field at a time, so that each check is met whatever the draw
_BOUNDARIES = (
    [_GOOD]
    + [
        _GOOD | {k: v}
        for k, v in [
            ("v", 2),
            ("v", True),
            ("v", 1.0),
            ("src", ""),
            ("src", "x" * 65),
            ("seq", -1),
            ("seq", 2**63),
            ("seq", True),
            ("t_send", -1e-9),
            ("t_capture", 1.000001e12),
            ("u_mA", -1000.001),
            ("u_mA", float("nan")),
            ("mode", "Track"),
            ("beam_hold", 1),
            ("ref_mm", 10_000.001),
            ("est_mm", float("-inf")),
        ]
    ]
    + [{k: v for k, v in _GOOD.items() if k != gone} for gone in _GOOD]
)

test_nothing_invalid_is_accepted, test_long_nothing_invalid_is_accepted = _tests(
    check_nothing_invalid_is_accepted,
    examples=[{"m": m, "cuts": []} for m in _BOUNDARIES],
    m=command_maps(),
    cuts=cuts,
)

# ------------------------------------------------------------------ 3: resynchronisation


@st.composite
def valid_commands(draw):
    m = {k: draw(v) for k, v in COMMAND_FIELDS.items()}
    return CommandFrame(
        src=m["src"],
        seq=m["seq"],
        t_send=float(m["t_send"]),
        t_capture=float(m["t_capture"]),
        u_mA=float(m["u_mA"]),
        mode=m["mode"],
        beam_hold=m["beam_hold"],
        ref_mm=float(m["ref_mm"]),
        est_mm=float(m["est_mm"]),
    )


def check_a_valid_frame_after_garbage_is_decoded(garbage, frame, cuts):
    """Garbage may swallow frames behind it into an object of up to ``max_frame`` bytes, so
    the frame is repeated past that reach; one copy must come out."""
    enc = encode(frame)
    copies = (MAX_FRAME + 1 + len(garbage)) // len(enc) + 2
    got = _feed_in_chunks(FrameDecoder(), garbage + enc * copies, cuts)
    assert frame in got


test_a_valid_frame_after_garbage_is_decoded, test_long_a_valid_frame_after_garbage_is_decoded = (
    _tests(
        check_a_valid_frame_after_garbage_is_decoded,
        garbage=st.binary(min_size=1, max_size=300),
        frame=valid_commands(),
        cuts=cuts,
    )
)


@pytest.mark.parametrize("v", [True, 1.0], ids=["true", "float"])
def test_schema_version_must_be_the_integer_1(v):
    m = {
        "v": v,
        "type": "command",
        "src": "central",
        "seq": 1,
        "t_send": 1.0,
        "t_capture": 1.0,
        "u_mA": 0.0,
        "mode": "hold",
        "beam_hold": True,
        "ref_mm": 700.0,
        "est_mm": 700.0,
    }
    dec = FrameDecoder()
    dec.feed(msgpack.packb(m))
    assert list(dec.iter_frames()) == []
