"""Central's beam permit on real pipes: a stand-in actuator answering each command, the
cameras fed; the permit lost when the actuator falls silent, stops reading, or an e-stop."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from fusion_svc.estop import clear_flag, write_flag
from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.wire import ActuatorFrame, BeamFrame, CommandFrame, TrackFrame


def _track(w, sensor, now):
    return TrackFrame(
        f"tracker.{sensor}", w.next_seq, now, sensor, now - 0.02, (700.0, 0.0),
        ((6.4, 10.9), (10.9, 38.1)), 700.0, 60.0, (0.1, 0.2), "tracking", (100, 100, 80, 80),
        30.0, "cpu",
    )  # fmt: skip


class _Rig:
    """Feeds the cameras, answers commands as an actuator would, collects beam frames."""

    def __init__(self, d):
        self.d = d
        self.cams = {s: FifoWriter(d / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
        self.cmd: FifoReader | None = FifoReader(d / "command")
        self.act = FifoWriter(d / "actuator", tap=False)
        self.beam = FifoReader(d / "beam")
        self.answer = True
        self.frames: list[tuple[float, BeamFrame]] = []
        self.commands: list[CommandFrame] = []
        self.t_answer = 0.0  # t_send of the last actuator frame
        self._feed = 0.0

    def step(self):
        now = time.monotonic()
        if now >= self._feed:
            for s, w in self.cams.items():
                w.send(_track(w, s, now))
            self._feed = now + 1 / 30
        if self.cmd is not None:
            for c in self.cmd.read():
                self.commands.append(c)
                if self.answer:
                    t = time.monotonic()
                    self.act.send(ActuatorFrame("actuator", self.act.next_seq, t, "track",
                                                max(c.u_mA, 0.0), max(-c.u_mA, 0.0)))  # fmt: skip
                    self.t_answer = t
        self.frames += [(time.monotonic(), f) for f in self.beam.read()]

    def until(self, pred, timeout=10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.step()
            if self.frames and pred(self.frames[-1][1]):
                return self.frames[-1]
            time.sleep(0.002)
        return None

    def close(self):
        for x in (*self.cams.values(), self.act, self.beam, self.cmd):
            if x is not None:
                x.close()


@pytest.fixture
def rig(tmp_path):
    r = _Rig(tmp_path)
    p = subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", "central", "--fifo-dir", str(tmp_path),
         "--duration", "40"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield r
    finally:
        p.kill()
        p.wait(timeout=10)
        r.close()


def test_the_permit_needs_a_fresh_applying_actuator_and_no_estop(rig):
    assert rig.until(lambda f: f.permit, timeout=20), "never permitted"
    # the actuator falls silent (hung: its pipe still read): held within the age bound
    rig.answer = False
    t_lost, f = rig.until(lambda f: not f.permit)
    assert f.reason == "actuator" and "silent" in f.detail
    late = f.t_send - rig.t_answer
    assert 0.15 <= late <= 0.15 + 0.048 + 0.03, late  # the bound, then the next tick
    rig.answer = True
    assert rig.until(lambda f: f.permit)
    # the actuator is gone (nobody reads the command pipe): held at the next tick
    rig.cmd.close()
    rig.cmd = None
    t_gone = time.monotonic()
    t_lost, f = rig.until(lambda f: not f.permit)
    assert f.reason == "actuator" and "no reader" in f.detail
    assert t_lost - t_gone < 0.048 + 0.05
    rig.cmd = FifoReader(rig.d / "command")
    assert rig.until(lambda f: f.permit)
    # e-stop: held, the command is hold too, until cleared
    write_flag(rig.d, "hold", by="test")
    _, f = rig.until(lambda f: not f.permit)
    assert f.reason == "estop" and "by test" in f.detail
    n = len(rig.commands)
    rig.until(lambda f: False, timeout=0.3)
    assert rig.commands[n + 1 :] and all(c.mode == "hold" for c in rig.commands[n + 1 :])
    assert (rig.d / "estop").exists()  # central never clears it
    clear_flag(rig.d)
    _, f = rig.until(lambda f: f.reason != "estop")
    # settled again first (settle_s, 1 s): the gate starts afresh ('startup'), or the
    # trajectory, planned again from the fused depth after the hold, moves ('settling')
    assert f.reason in ("startup", "settling")
    assert rig.until(lambda f: f.permit)
