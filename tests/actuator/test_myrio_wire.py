"""The myRIO link's frames, key file, replay rule and limits, without sockets."""

from __future__ import annotations

import os
import struct

import msgpack
import pytest

from fusion_svc.actuator.myrio_wire import (
    AGENT_TO_HOST,
    HOST_TO_AGENT,
    TAG_LEN,
    AgentLimits,
    FrameSplitter,
    Refused,
    ReplayGuard,
    decode_body,
    load_key,
    parse_currents,
    seal,
    write_new_key,
)
from fusion_svc.actuator.valves import ValveCurrents
from fusion_svc.errors import ConfigError

KEY = b"k" * 64


# ------------------------------------------------------------------ the key file


def test_a_new_key_file_is_0600_and_loads(tmp_path):
    p = tmp_path / "key"
    write_new_key(p)
    assert p.stat().st_mode & 0o777 == 0o600
    assert len(load_key(p)) == 64
    with pytest.raises(FileExistsError):
        write_new_key(p)  # never overwrites


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660, 0o700 | 0o044], ids=oct)
def test_a_key_file_readable_by_others_is_refused_naming_path_and_mode(tmp_path, mode):
    p = tmp_path / "key"
    write_new_key(p)
    p.chmod(mode)
    with pytest.raises(ConfigError, match=rf"{p}: expected mode 0600 .* found {mode:04o}"):
        load_key(p)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give the file to another user")
def test_a_key_file_owned_by_another_user_is_refused(tmp_path):
    p = tmp_path / "key"
    write_new_key(p)
    os.chown(p, 65534, -1)
    with pytest.raises(ConfigError, match=rf"{p}: expected owner uid 0, found uid 65534"):
        load_key(p)


def test_a_symlinked_short_or_missing_key_file_is_refused(tmp_path):
    real = tmp_path / "real"
    write_new_key(real)
    link = tmp_path / "link"
    link.symlink_to(real)
    with pytest.raises(ConfigError, match="link: cannot open"):
        load_key(link)
    short = tmp_path / "short"
    fd = os.open(short, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, b"tooshort\n")
    os.close(fd)
    with pytest.raises(ConfigError, match="expected >= 32 bytes of key, found 8"):
        load_key(short)
    with pytest.raises(ConfigError, match="cannot open"):
        load_key(tmp_path / "absent")
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(ConfigError, match="expected a regular file"):
        load_key(d)


# ------------------------------------------------------------------ framing


def test_frames_fed_one_byte_at_a_time_are_decoded():
    data = b"".join(seal(KEY, HOST_TO_AGENT, {"type": "cmd", "seq": i}) for i in range(3))
    sp = FrameSplitter(KEY, HOST_TO_AGENT)
    got = []
    for b in data:
        sp.feed(bytes([b]))
        while (m := sp.next()) is not None:
            got.append(m["seq"])
    assert got == [0, 1, 2]


@pytest.mark.parametrize(
    "key, label",
    [(b"x" * 64, HOST_TO_AGENT), (KEY, AGENT_TO_HOST)],
    ids=["wrong-key", "reflected"],
)
def test_a_frame_with_another_key_or_direction_fails_the_tag(key, label):
    sp = FrameSplitter(KEY, HOST_TO_AGENT)
    sp.feed(seal(key, label, {"type": "cmd"}))
    with pytest.raises(Refused, match="HMAC-SHA256") as e:
        sp.next()
    assert e.value.reason == "auth"


def test_every_flipped_bit_fails_the_tag():
    frame = seal(KEY, HOST_TO_AGENT, {"type": "cmd", "ao0_mA": 1.0})
    for i in range(2, len(frame)):  # the length field is checked separately
        bad = bytearray(frame)
        bad[i] ^= 0x10
        sp = FrameSplitter(KEY, HOST_TO_AGENT)
        sp.feed(bytes(bad))
        with pytest.raises(Refused) as e:
            sp.next()
        assert e.value.reason == "auth"


@pytest.mark.parametrize("n", [0, TAG_LEN + 1, 513, 0x5B5B], ids=str)
def test_an_impossible_length_is_refused_before_anything_is_read(n):
    sp = FrameSplitter(KEY, HOST_TO_AGENT)
    sp.feed(struct.pack(">H", n))
    with pytest.raises(Refused, match="expected a length") as e:
        sp.next()
    assert e.value.reason == "size"


def test_the_buffer_is_bounded():
    sp = FrameSplitter(KEY, HOST_TO_AGENT)
    sp.feed(b"\x00" * sp.max_buffer)
    assert sp.room == 0
    with pytest.raises(Refused) as e:
        sp.feed(b"\x00")
    assert e.value.reason == "buffer"


def test_seal_refuses_an_oversized_body():
    with pytest.raises(Refused, match="expected <= 512 bytes"):
        seal(KEY, HOST_TO_AGENT, {"x": "a" * 600})


@pytest.mark.parametrize(
    "body",
    [
        b"\x91" * 4000 + b"\xc0",
        b"[" * 4000,
        msgpack.packb(list(range(17))),
        msgpack.packb({str(i): i for i in range(17)}),
        msgpack.packb([1, 2]),
        msgpack.packb({1: 2}),
        msgpack.packb({"a": 1}) + b"\x00",
        msgpack.packb({"a": msgpack.ExtType(1, b"x")}),
        b"\x81",
        b"",
    ],
    ids=[
        "deep-msgpack",
        "deep-json",
        "long-array",
        "long-map",
        "not-map",
        "int-key",
        "extra-bytes",
        "ext",
        "truncated",
        "empty",
    ],
)
def test_decode_body_refuses_without_raising_anything_else(body):
    with pytest.raises(Refused) as e:
        decode_body(body)
    assert e.value.reason == "parse"


# ------------------------------------------------------------------ replay


def _msg(**kw):
    return {"sid": b"s" * 16, "seq": 1, "echo": 10.0} | kw


def test_replay_guard_accepts_increasing_seq_within_the_window():
    g = ReplayGuard(b"s" * 16, 0.25)
    assert g.check(_msg(seq=1), 10.1) == 1
    assert g.check(_msg(seq=5, echo=10.1), 10.2) == 5


@pytest.mark.parametrize(
    "msg, now, reason",
    [
        (_msg(sid=b"t" * 16), 10.1, "session"),
        (_msg(seq=None), 10.1, "replay"),
        (_msg(seq=1.5), 10.1, "replay"),
        (_msg(seq=3), 10.1, "replay"),  # not > 3 (set below)
        (_msg(seq=4, echo=9.0), 10.1, "stale"),
        (_msg(seq=4, echo=10.5), 10.1, "stale"),  # echo from the future: not ours
        (_msg(seq=4, echo=float("nan")), 10.1, "parse"),
    ],
    ids=["other-session", "no-seq", "float-seq", "old-seq", "old-echo", "future-echo", "nan"],
)
def test_replay_guard_refuses(msg, now, reason):
    g = ReplayGuard(b"s" * 16, 0.25, last_seq=3)
    with pytest.raises(Refused) as e:
        g.check(msg, now)
    assert e.value.reason == reason and g.last_seq == 3


@pytest.mark.parametrize(
    "msg, reason, found",
    [
        (_msg(seq=True), "replay", "seq: expected an integer, found True (bool)"),
        (_msg(seq=1.0), "replay", "seq: expected an integer, found 1.0 (float)"),
        (_msg(echo=True), "parse", "echo: expected a finite number, found True (bool)"),
    ],
    ids=["bool-seq", "integral-float-seq", "bool-echo"],
)
def test_replay_guard_refuses_a_bool_or_float_as_a_number(msg, reason, found):
    g = ReplayGuard(b"s" * 16, 10.0)  # last_seq 0: seq true (== 1) would pass by value
    with pytest.raises(Refused) as e:
        g.check(msg, 10.0)
    assert e.value.reason == reason and str(e.value) == found and g.last_seq == 0


@pytest.mark.parametrize("key", ["ao0_mA", "ao1_mA"])
def test_parse_currents_refuses_a_bool(key):
    msg = {"ao0_mA": 0.0, "ao1_mA": 0.0} | {key: True}  # true == 1 mA by value
    with pytest.raises(Refused, match=rf"{key}: expected a finite number, found True \(bool\)"):
        parse_currents(msg, AgentLimits())


# ------------------------------------------------------------------ limits


def test_parse_currents_within_and_beyond_the_limits():
    lim = AgentLimits(100.0, 50.0)
    assert parse_currents({"ao0_mA": 100, "ao1_mA": 0}, lim) == ValveCurrents(100.0, 0.0)
    for ao0, ao1 in ((100.5, 0), (0, 50.5), (10, 10), (-1, 0)):
        with pytest.raises(Refused) as e:
            parse_currents({"ao0_mA": ao0, "ao1_mA": ao1}, lim)
        assert e.value.reason == "limits"
    with pytest.raises(Refused, match="ao1_mA: expected a finite number, found None"):
        parse_currents({"ao0_mA": 1.0}, lim)
    with pytest.raises(ConfigError, match="max_inlet_mA"):
        AgentLimits(0.0, 1.0)
