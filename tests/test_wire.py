import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion_svc import wire
from fusion_svc.errors import FrameError
from fusion_svc.wire import CommandFrame, FrameDecoder, TrackFrame


def track(**kw) -> TrackFrame:
    base = dict(
        src="tracker.xbox360",
        seq=7,
        t_send=100.5,
        sensor="xbox360",
        t_capture=100.48,
        x=(700.0, -1.5),
        P=((4.0, 0.5), (0.5, 9.0)),
        z=701.2,
        R=70.0,
        K=(0.3, 0.8),
        state="tracking",
        face=(100, 120, 80, 80),
        fps=30.0,
        detector="cpu",
    )
    return TrackFrame(**(base | kw))


def command(**kw) -> CommandFrame:
    base = dict(
        src="central",
        seq=3,
        t_send=100.6,
        t_capture=100.48,
        u_mA=120.0,
        mode="track",
        beam_hold=False,
        ref_mm=690.0,
        est_mm=699.0,
    )
    return CommandFrame(**(base | kw))


@pytest.mark.parametrize(
    "frame",
    [
        track(),
        track(z=None, K=None, face=None, state="lost"),
        command(),
        command(mode="hold", beam_hold=True),
    ],
    ids=["track", "track-lost", "command", "command-hold"],
)
def test_round_trip(frame):
    data = wire.encode(frame)
    assert len(data) <= wire.MAX_FRAME
    assert wire.from_map(msgpack.unpackb(data)) == frame


def test_stream_one_byte_at_a_time():
    frames = [track(seq=i) for i in range(5)] + [command(seq=1)]
    data = b"".join(wire.encode(f) for f in frames)
    dec = FrameDecoder()
    out = []
    for b in data:
        dec.feed(bytes([b]))
        out.extend(dec)
    assert out == frames
    assert dec.rejected == 0 and dec.garbage_bytes == 0 and dec.pending == 0


def test_half_a_frame_is_not_yet():
    data = wire.encode(track())
    dec = FrameDecoder()
    dec.feed(data[:-1])
    assert list(dec) == [] and dec.pending == len(data) - 1 and dec.rejected == 0
    dec.feed(data[-1:])
    assert list(dec) == [track()]


def test_garbage_between_frames_is_skipped_and_counted():
    a, b = wire.encode(track(seq=1)), wire.encode(track(seq=2))
    dec = FrameDecoder()
    dec.feed(b"\x00\x01hello" + a + b"\xc1\xc1" + b)
    assert [f.seq for f in dec] == [1, 2]
    assert dec.garbage_bytes == 9


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("x", [float("nan"), 0.0], "x\\[0\\] expected finite"),
        ("x", [700.0], "x expected a list of 2"),
        ("R", -1.0, "R expected in"),
        ("state", "dancing", "state expected one of"),
        ("P", [[1.0, 5.0], [5.0, 1.0]], "positive definite"),
        ("P", [[0.0, 0.0], [0.0, 0.0]], "positive definite"),  # singular: trusted infinitely
        ("P", [[4.0, 2.0], [2.0, 1.0]], "positive definite"),  # correlation 1: singular too
        ("P", [[1e-9, 0.0], [0.0, 1.0]], "variances >= 1e-06"),
        ("seq", True, "seq expected an int"),
        ("v", 2, "v expected the integer 1, found 2 \\(int\\)"),
        ("detector", "tpu", "detector expected one of"),
    ],
    ids=[
        "nan",
        "short-x",
        "negative-R",
        "bad-state",
        "non-psd-P",
        "zero-P",
        "singular-P",
        "tiny-variance-P",
        "bool-seq",
        "version",
        "detector",
    ],
)
def test_bad_values_rejected_with_message(key, value, match):
    m = wire.to_json_dict(track()) | {key: value}
    with pytest.raises(FrameError, match=match):
        wire.from_map(m)


def test_missing_key_named():
    m = wire.to_json_dict(command())
    del m["u_mA"]
    with pytest.raises(FrameError, match="missing key 'u_mA'"):
        wire.from_map(m)


def test_unknown_keys_ignored():
    m = wire.to_json_dict(command()) | {"extra": [1, 2, 3]}
    assert wire.from_map(m) == command()


def test_invalid_frame_in_stream_counted_not_raised():
    bad = msgpack.packb(wire.to_json_dict(track()) | {"x": [math.inf, 0.0]})
    dec = FrameDecoder()
    dec.feed(bad + wire.encode(track(seq=9)))
    assert [f.seq for f in dec] == [9]
    assert dec.rejected == 1 and "finite" in dec.last_error


def test_huge_map_header_does_not_stall_the_stream():
    # map32 announcing 2**31 entries: can never complete within MAX_FRAME
    dec = FrameDecoder()
    dec.feed(b"\xdf\x7f\xff\xff\xff" + b"\x00" * (wire.MAX_FRAME + 10) + wire.encode(track()))
    assert list(dec) == [track()]


def test_oversized_frame_refused_on_encode():
    with pytest.raises(FrameError, match="expected <= 4096 bytes"):
        wire.encode(track(src="x" * 5000))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(min_value=0, max_value=400))
def test_any_garbage_never_raises_and_resyncs(junk, cut):
    good = wire.encode(track(seq=42))
    dec = FrameDecoder()
    stream = junk + good + good
    for i in range(0, len(stream), max(cut, 1)):
        dec.feed(stream[i : i + max(cut, 1)])
        list(dec)
    # garbage can swallow at most the first good frame (a map header in it may eat it)
    dec2 = FrameDecoder()
    dec2.feed(junk + good + good + good)
    assert sum(1 for f in dec2 if getattr(f, "seq", None) == 42) >= 1


def test_map_looking_garbage_does_not_stall_on_later_frames():
    # fixmap(1) + fixarray(3): would swallow the next three frames as its key
    good = wire.encode(track(seq=42))
    dec = FrameDecoder()
    dec.feed(b"\x81\x93" + good + good + good)
    assert [f.seq for f in dec] == [42, 42, 42]
    assert dec.garbage_bytes == 2


def test_raw_records_split_anywhere_come_out_whole():
    # recordings are raw maps; a half-received record must never be mistaken for garbage
    recs = [
        {"pipe": "track.xbox360", "t_rx": 1.0 + i / 3, "frame": {"x": [700.0 + i / 7, 0.1]}}
        for i in range(200)
    ]
    data = b"".join(wire.pack_map(r) for r in recs)
    dec = FrameDecoder()
    out = []
    for i in range(0, len(data), 100):
        dec.feed(data[i : i + 100])
        out.extend(dec.iter_maps())
    assert out == recs and dec.garbage_bytes == 0


def _streams():
    a, b, c = wire.encode(track(seq=1)), wire.encode(command(seq=2)), wire.encode(track(seq=3))
    bad = msgpack.packb(wire.to_json_dict(track()) | {"x": [math.inf, 0.0]})
    return {
        "clean": a + b + c,
        "garbage-between": b"\x00\x01hello" + a + b"\xc1\xc1" + b + c,
        "map-looking-garbage": b"\x81\x93" + a + b + c,
        "invalid-frame": a + bad + c,
        "huge-map-header": b"\xdf\x7f\xff\xff\xff" + b"\x00" * (wire.MAX_FRAME + 10) + a,
    }


@pytest.mark.parametrize("name", list(_streams()), ids=list(_streams()))
def test_one_byte_at_a_time_equals_one_big_feed(name):
    data = _streams()[name]
    whole = FrameDecoder()
    whole.feed(data)
    expected = list(whole)
    dec = FrameDecoder()
    out = []
    for b in data:
        dec.feed(bytes([b]))
        out.extend(dec)
    assert out == expected and expected
    assert (dec.frames, dec.rejected, dec.garbage_bytes, dec.pending) == (
        whole.frames,
        whole.rejected,
        whole.garbage_bytes,
        whole.pending,
    )


def test_stalled_half_frame_then_its_rest(monkeypatch):
    data = wire.encode(track())
    probes = []
    real = msgpack.unpackb
    monkeypatch.setattr(wire.msgpack, "unpackb", lambda *a, **k: probes.append(1) or real(*a, **k))
    dec = FrameDecoder()
    dec.feed(data[:100])
    assert list(dec) == [] and dec.pending == 100
    tried = len(probes)
    assert list(dec) == [] and len(probes) == tried  # no new bytes: nothing is tried again
    assert (dec.rejected, dec.garbage_bytes, dec.last_error) == (0, 0, None)
    dec.feed(data[100:])
    assert list(dec) == [track()] and dec.pending == 0 and dec.garbage_bytes == 0


def test_later_map_starts_behind_a_stalled_head_are_tried_once(monkeypatch):
    # the head waits for a 4000-byte bin; behind it, 2000 bytes that each start a complete
    # (empty, so invalid) map: each is tried once however often the decoder is iterated
    head = b"\x81\xa1k\xc5\x0f\xa0"
    tail = b"\x80" * 2000
    probes = []
    real = msgpack.unpackb
    monkeypatch.setattr(wire.msgpack, "unpackb", lambda *a, **k: probes.append(1) or real(*a, **k))
    dec = FrameDecoder()
    data = head + tail
    for i in range(0, len(data), 100):
        dec.feed(data[i : i + 100])
        assert list(dec) == []
    assert len(probes) == len(tail) and dec.pending == len(data)
    dec.feed(b"\x00" * (4000 - len(tail)) + wire.encode(track(seq=5)))
    assert [f.seq for f in dec] == [5]
    assert dec.rejected == 1 and "missing key 'type'" in dec.last_error  # the head, a map


def test_frames_and_maps_are_two_iterators():
    record = wire.pack_map({"pipe": "command", "t_rx": 1.0, "frame": wire.to_json_dict(command())})
    data = record + wire.encode(track())
    maps, frames = FrameDecoder(), FrameDecoder()
    maps.feed(data), frames.feed(data)
    assert [m.get("pipe", m.get("type")) for m in maps.iter_maps()] == ["command", "track"]
    assert maps.rejected == 0
    assert list(frames.iter_frames()) == [track()] and frames.rejected == 1
    assert "missing key 'type'" in frames.last_error  # the record is no frame


def test_a_flood_past_the_buffer_bound_stays_bounded():
    frames = [wire.encode(track(seq=i)) for i in range(200)]
    dec = FrameDecoder()
    for f in frames:  # never iterated: the oldest bytes are pushed out
        dec.feed(f)
        assert dec.pending <= dec.max_buffer
    total = sum(map(len, frames))
    assert dec.garbage_bytes == total - dec.max_buffer
    assert f"more than {dec.max_buffer} bytes waiting" in dec.last_error
    seqs = [f.seq for f in dec]  # the newest frames survive, in order
    assert seqs == list(range(200 - len(seqs), 200)) and len(seqs) >= 60
    dec.feed(b"\x00" * (3 * dec.max_buffer) + frames[0])  # one feed larger than the bound
    assert dec.pending <= dec.max_buffer and [f.seq for f in dec] == [0]


def test_a_head_that_never_completes_stays_bounded():
    dec = FrameDecoder()
    dec.feed(b"\x81\xa1k\xc6\x00\x00\xff\xff")  # a bin announcing 65535 bytes: over max_frame
    for _ in range(100):
        dec.feed(b"\x00" * 1000)
        assert list(dec) == [] and dec.pending <= dec.max_frame
    dec.feed(wire.encode(track(seq=8)))
    assert [f.seq for f in dec] == [8]


@pytest.mark.parametrize(
    "pieces",
    ["4KiB", "frame", "byte"],
    ids=["4KiB-chunks", "one-frame-per-feed", "one-byte-per-feed"],
)
@pytest.mark.parametrize("validated", [True, False], ids=["iter_frames", "iter_maps"])
def test_one_unpacker_per_stream_not_per_frame(monkeypatch, pieces, validated):
    made = []
    real = msgpack.Unpacker
    monkeypatch.setattr(wire.msgpack, "Unpacker", lambda *a, **k: made.append(1) or real(*a, **k))
    frames = [wire.encode(track(seq=i)) for i in range(20 if pieces == "byte" else 300)]
    data = b"".join(frames)
    chunks = {
        "4KiB": [data[i : i + 4096] for i in range(0, len(data), 4096)],
        "frame": frames,
        "byte": [data[i : i + 1] for i in range(len(data))],
    }[pieces]
    dec = FrameDecoder()
    n = 0
    for c in chunks:
        dec.feed(c)
        n += sum(1 for _ in (dec.iter_frames() if validated else dec.iter_maps()))
    assert n == len(frames) and dec.pending == 0
    assert len(made) == 1


def test_buffer_must_hold_a_frame():
    with pytest.raises(ValueError, match="expected 0 < max_frame < max_buffer"):
        FrameDecoder(max_frame=4096, max_buffer=4096)


# ---------------------------------------------------------------- setpoint frames


def setpoint(**kw) -> wire.SetpointFrame:
    """An absolute set-point frame (695 mm), or a relative one when ``by_mm`` is given."""
    base = dict(src="setpoint", seq=0, t_send=100.7) | ({} if "by_mm" in kw else {"ref_mm": 695.0})
    return wire.SetpointFrame(**(base | kw))


@pytest.mark.parametrize(
    "frame",
    [setpoint(), setpoint(by_mm=-5.0), setpoint(by_mm=0.0)],
    ids=["absolute", "relative", "zero-move"],
)
def test_setpoint_round_trip_puts_only_the_given_form_on_the_wire(frame):
    data = wire.encode(frame)
    m = msgpack.unpackb(data)
    assert m["type"] == "setpoint" and ("ref_mm" in m) != ("by_mm" in m)
    assert wire.from_map(m) == frame


def test_setpoint_frames_one_byte_at_a_time_among_others():
    frames = [track(seq=1), setpoint(seq=0), setpoint(seq=1, by_mm=2.5), command(seq=2)]
    data = b"".join(wire.encode(f) for f in frames)
    dec = FrameDecoder()
    out = []
    for b in data:
        dec.feed(bytes([b]))
        out.extend(dec)
    assert out == frames
    assert dec.rejected == 0 and dec.garbage_bytes == 0 and dec.pending == 0


def _setpoint_map(**kw) -> dict:
    return {"v": 1, "type": "setpoint", "src": "setpoint", "seq": 0, "t_send": 100.7} | kw


@pytest.mark.parametrize(
    "m,match",
    [
        (
            _setpoint_map(ref_mm=695.0, by_mm=-5.0),
            "exactly one of 'ref_mm'.*found ref_mm and by_mm",
        ),
        (_setpoint_map(), "exactly one of 'ref_mm'.*found neither"),
        (_setpoint_map(ref_mm=float("nan")), "ref_mm expected finite"),
        (_setpoint_map(by_mm=float("-inf")), "by_mm expected finite"),
        (_setpoint_map(ref_mm=None), "ref_mm expected a number, found None"),
        (_setpoint_map(by_mm=True), "by_mm expected a number, found True"),
        (_setpoint_map(ref_mm=-700.0), "ref_mm expected in \\[0, 10000\\]"),
        (_setpoint_map(by_mm=1e6), "by_mm expected in \\[-10000, 10000\\]"),
        ({k: v for k, v in _setpoint_map(ref_mm=695.0).items() if k != "src"}, "missing key 'src'"),
    ],
    ids=["both", "neither", "nan", "inf", "nil", "bool", "negative-depth", "huge-move", "no-src"],
)
def test_bad_setpoint_frames_rejected_with_message(m, match):
    with pytest.raises(FrameError, match=match):
        wire.from_map(m)


def test_a_bad_setpoint_frame_is_counted_by_the_decoder_not_raised():
    dec = FrameDecoder()
    dec.feed(msgpack.packb(_setpoint_map(ref_mm=695.0, by_mm=1.0)) + wire.encode(setpoint(seq=4)))
    assert [f.seq for f in dec] == [4]
    assert dec.rejected == 1 and "exactly one" in dec.last_error


def test_setpoint_unknown_keys_ignored():
    assert wire.from_map(_setpoint_map(by_mm=-5.0, note="raise a little")) == setpoint(by_mm=-5.0)


@pytest.mark.parametrize("kw", [{"ref_mm": 695.0, "by_mm": 1.0}, {}], ids=["both", "neither"])
def test_a_setpoint_frame_cannot_be_built_with_both_or_neither(kw):
    with pytest.raises(FrameError, match="exactly one of ref_mm"):
        wire.SetpointFrame(src="setpoint", seq=0, t_send=1.0, **kw)
