"""Fault suite, pipes: garbage and half frames in every pipe, a reader that stops reading, a
frozen camera, clock-skewed frames — on one running simulated set (``up --sim``).

Each fault is asserted from the taps and the status files: the processes stay up (same pids),
the bad input is counted, and the loop keeps commanding.
"""

from __future__ import annotations

import os
import signal
import time

import msgpack
import pytest

from fusion_svc import wire
from fusion_svc.status import read_status
from tests.faults.simset import SimSet

pytestmark = [pytest.mark.slow, pytest.mark.faults]


@pytest.fixture(scope="module")
def simset(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipefaults")
    fifo = root / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(fifo, root / "logs", duration_s=300, taps=("command", "track.kinect_v2"))
    try:
        ok = s.pump(60, lambda: sum(f["mode"] == "track" for _, f in s.frames["command"]) > 40)
        assert ok, "the set never reached track mode"
        yield s
    finally:
        s.stop()
        s.kill_all()


def _writer(path) -> int:
    return os.open(path, os.O_WRONLY | os.O_NONBLOCK)


def _track(seq: int, t: float, d_mm: float) -> wire.TrackFrame:
    """An xbox360 track frame from the fault injector, sent and captured at ``t``."""
    return wire.TrackFrame(
        src="fault",
        seq=seq,
        t_send=t,
        sensor="xbox360",
        t_capture=t,
        x=(d_mm, 0.0),
        P=((1.0, 0.0), (0.0, 1.0)),
        z=d_mm,
        R=20.0,
        K=None,
        state="tracking",
        face=None,
        fps=30.0,
        detector="cpu",
    )


def _still_commanding(s: SimSet, seconds: float = 1.5) -> None:
    t = time.monotonic()
    s.pump(seconds)
    got = s.since("command", t)
    assert len(got) >= seconds / 0.048 * 0.5, f"only {len(got)} commands in {seconds} s"


def test_garbage_and_half_frames_in_every_pipe_are_counted_and_skipped(simset):
    s = simset
    before = s.pids()
    # a valid frame's first half, then garbage, then a whole valid frame: for each reader
    track = wire.encode(_track(0, time.monotonic(), 700.0))
    junk = b"\xc1\xff\x00garbage" + msgpack.packb([[[[1]]]]) + b"\x92" * 64
    for pipe in ("track.xbox360", "track.kinect_v2", "command", "setpoint"):
        fd = _writer(s.fifo_dir / pipe)
        try:
            os.write(fd, track[: len(track) // 2])
            os.write(fd, junk)
        finally:
            os.close(fd)
    _still_commanding(s, 2.0)
    assert s.pids() == before, "a process died or was restarted on garbage"
    st = read_status(s.fifo_dir)
    central_bad = sum(st["central"]["garbage_bytes"].values()) + sum(
        st["central"]["rejected"].values()
    )
    assert central_bad > 0, st["central"]["garbage_bytes"]
    assert st["actuator"]["garbage_bytes"] + st["actuator"]["rejected"] > 0


def test_a_tap_reader_that_never_reads_does_not_block_central(simset):
    s = simset
    fd = os.open(s.fifo_dir / "tap" / "command", os.O_RDONLY | os.O_NONBLOCK)
    try:
        ticks0 = read_status(s.fifo_dir)["central"]["ticks"]
        _still_commanding(s, 3.0)  # the tap fills and stays full for most of this
        assert read_status(s.fifo_dir)["central"]["ticks"] > ticks0 + 20
    finally:
        os.close(fd)


def test_an_actuator_that_stops_reading_leaves_central_ticking(simset):
    """SIGSTOP the actuator: its command pipe fills; central drops and counts, never blocks."""
    s = simset
    act = s.pids()["actuator"]
    st0 = read_status(s.fifo_dir)["central"]
    os.kill(act, signal.SIGSTOP)
    try:
        _still_commanding(s, 2.0)  # the tap's view: central goes on
    finally:
        os.kill(act, signal.SIGCONT)
    s.pump(1.5)  # a status file written after the stop
    st1 = read_status(s.fifo_dir)["central"]
    assert st1["ticks"] > st0["ticks"] + 20
    assert st1["commands_dropped"] > st0["commands_dropped"], "full pipe not counted"
    assert s.pids()["actuator"] == act


def test_a_frozen_camera_leaves_the_fusion_and_rejoins(simset):
    s = simset
    v2 = s.pids()["tracker.kinect_v2"]
    os.kill(v2, signal.SIGSTOP)
    try:
        left = s.pump(
            5.0,
            lambda: "kinect_v2" not in (read_status(s.fifo_dir)["central"].get("healthy") or []),
        )
        _still_commanding(s, 1.0)  # the other camera carries the loop
    finally:
        os.kill(v2, signal.SIGCONT)
    assert left, "a frozen camera stayed in the fusion"
    back = s.pump(
        10.0, lambda: "kinect_v2" in (read_status(s.fifo_dir)["central"].get("healthy") or [])
    )
    assert back, "the camera did not rejoin after it thawed"


def test_clock_skewed_track_frames_are_refused_and_counted(simset):
    s = simset
    st0 = read_status(s.fifo_dir)["central"]
    refused0 = sum((st0.get("time_refused_frames") or {}).values())
    now = time.monotonic()
    frames = [_track(10**6 + i, t, 650.0) for i, t in enumerate((now + 3600.0, now - 600.0))]
    fd = _writer(s.fifo_dir / "track.xbox360")
    try:
        for f in frames:
            os.write(fd, wire.encode(f))
    finally:
        os.close(fd)
    t = time.monotonic()
    s.pump(2.0)
    st1 = read_status(s.fifo_dir)["central"]
    assert sum(st1["time_refused_frames"].values()) >= refused0 + 2
    # genuine frames still count: both cameras stay in the fusion, the 650 mm never shows
    assert set(st1["healthy"]) == {"xbox360", "kinect_v2"}
    est = [f["est_mm"] for f in s.since("command", t) if f["mode"] == "track"]
    assert est and min(est) > 680.0, "a refused frame moved the fused depth"
