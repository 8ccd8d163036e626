"""`fusion-svc beam`, the reference interlock: its fail-safe rule (pure) and the process."""

import subprocess
import sys
import time

import pytest

from fusion_svc.beam_cmd import PermitWatch
from fusion_svc.pipes import FifoWriter
from fusion_svc.wire import BeamFrame


def beam(t_send, permit=True, reason="", detail="", seq=0):
    return BeamFrame("central", seq, t_send, permit, reason, detail)


def test_no_frame_is_a_hold():
    w = PermitWatch()
    assert w.state(0.0) == (False, "startup", "no permit frame yet")


def test_a_permit_is_good_for_100_ms_after_it_was_sent_then_hold():
    w = PermitWatch(timeout_s=0.1)
    w.feed(beam(10.0), 10.01)
    assert w.state(10.0999)[0]
    assert w.state(10.1) == (False, "timeout", "no permit frame for 100 ms")


def test_a_hold_frame_ends_the_permit_at_once_and_names_the_reason():
    w = PermitWatch()
    w.feed(beam(10.0), 10.0)
    w.feed(beam(10.048, False, "actuator", "actuator silent"), 10.05)
    assert w.state(10.05) == (False, "actuator", "actuator silent")
    w.feed(beam(10.096), 10.1)
    assert w.state(10.1)[0]


def test_a_stale_permit_frame_permits_nothing_and_a_future_one_is_refused():
    w = PermitWatch()
    w.feed(beam(10.0), 10.2)  # sat in the pipe
    assert not w.state(10.2)[0]
    w = PermitWatch()
    w.feed(beam(1e9), 10.0)  # would permit for ever
    assert not w.state(10.0)[0] and w.refused == 1


def _spawn(fifo_dir, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", "beam", "--fifo-dir", str(fifo_dir), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _send_until(w, proc, stop_at, permit=True):
    while time.monotonic() < stop_at and proc.poll() is None:
        w.send(beam(time.monotonic(), permit, "" if permit else "position", "x", w.next_seq))
        time.sleep(0.048)


def test_the_consumer_exits_1_within_the_timeout_of_the_last_permit(fifo_dir):
    p = _spawn(fifo_dir, "--wait", "10")
    try:
        w = FifoWriter(fifo_dir / "beam", tap=False)
        end = time.monotonic() + 10
        while not w.send(beam(time.monotonic())) and time.monotonic() < end:
            time.sleep(0.01)  # until it opened the pipe
        _send_until(w, p, time.monotonic() + 0.5)
        last = time.monotonic()
        w.send(beam(last, seq=w.next_seq))
        assert p.wait(timeout=5) == 1
        lost = time.monotonic() - last
        out = p.stdout.read().splitlines()
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    assert [line.split(" ", 1)[1] for line in out] == [
        "HOLD startup: no permit frame yet",
        "PERMIT",
        "HOLD timeout: no permit frame for 100 ms",
    ]
    # it exits at t_send + 100 ms; the rest is this test noticing (provisional under load)
    assert 0.1 <= lost < 0.1 + 0.15, lost


def test_at_start_no_frame_is_a_hold_and_it_exits_1(fifo_dir):
    t0 = time.monotonic()
    p = _spawn(fifo_dir)
    assert p.wait(timeout=20) == 1
    assert "HOLD startup" in p.stdout.read()
    assert time.monotonic() - t0 < 15


def test_follow_prints_each_transition_and_keeps_running(fifo_dir):
    p = _spawn(fifo_dir, "--follow", "--duration", "3")
    try:
        w = FifoWriter(fifo_dir / "beam", tap=False)
        end = time.monotonic() + 10
        while not w.send(beam(time.monotonic(), False, "startup", "x")) and time.monotonic() < end:
            time.sleep(0.01)
        _send_until(w, p, time.monotonic() + 0.3, permit=False)
        _send_until(w, p, time.monotonic() + 0.3)
        time.sleep(0.3)  # silence: timeout
        _send_until(w, p, time.monotonic() + 0.3)
        assert p.wait(timeout=10) == 0
        states = [line.split(" ")[1:3] for line in p.stdout.read().splitlines()]
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    assert states == [
        ["HOLD", "startup:"],
        ["HOLD", "position:"],
        ["PERMIT"],
        ["HOLD", "timeout:"],
        ["PERMIT"],
        ["HOLD", "timeout:"],
    ]


@pytest.mark.parametrize("arg", [["--timeout-ms", "500"], ["--wait", "-1"]], ids=["long", "neg"])
def test_bad_arguments_exit_78(fifo_dir, arg):
    p = _spawn(fifo_dir, *arg)
    assert p.wait(timeout=20) == 78
    assert arg[0] in p.stderr.read()


def test_a_stopped_consumer_exits_1_not_0(fifo_dir):
    import signal

    p = _spawn(fifo_dir, "--follow")
    try:
        end = time.monotonic() + 20
        while not (fifo_dir / "beam").exists() and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 1
        assert "HOLD stopped" in p.stdout.read()
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
