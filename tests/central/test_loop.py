"""The central process on real pipes: command rate, track while fed, hold after a timeout."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.status import read_status
from fusion_svc.wire import CommandFrame, TrackFrame

DURATION_S = 3.0
FEED_S = 1.5  # after the first command


@pytest.fixture
def central(tmp_path):
    """A `fusion-svc central` child on pipes in tmp_path; killed and reaped afterwards."""
    procs: list[subprocess.Popen] = []

    def start(*extra: str) -> subprocess.Popen:
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fusion_svc",
                "central",
                "--fifo-dir",
                str(tmp_path),
                "--duration",
                str(DURATION_S),
                *extra,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        procs.append(p)
        return p

    try:
        yield start
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
            if p.stderr is not None:
                p.stderr.close()


def _frame(w: FifoWriter, sensor: str, now: float, d: float) -> TrackFrame:
    return TrackFrame(
        src=f"tracker.{sensor}",
        seq=w.next_seq,
        t_send=now,
        sensor=sensor,
        t_capture=now - 0.02,
        x=(d, 0.0),
        P=((6.4, 10.9), (10.9, 38.1)),
        z=d,
        R=60.0,
        K=(0.107, 0.182),
        state="tracking",
        face=(100, 100, 80, 80),
        fps=30.0,
        detector="cpu",
    )


def test_central_commands_at_ts_tracks_then_holds(tmp_path, central):
    cmd = FifoReader(tmp_path / "command")
    writers = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    proc = central()
    got: list[tuple[float, CommandFrame]] = []
    t_first = None
    deadline = time.monotonic() + 20.0
    next_feed = 0.0
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            now = time.monotonic()
            feeding = t_first is None or now < t_first + FEED_S
            if feeding and now >= next_feed:
                for s, w in writers.items():
                    w.send(_frame(w, s, now, 700.0 if s == "xbox360" else 701.0))
                next_feed = now + 1 / 30
            for f in cmd.read():
                got.append((now, f))
                if t_first is None and f.mode == "track":
                    t_first = now
            time.sleep(0.005)
        got += [(time.monotonic(), f) for f in cmd.read()]
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode()[-2000:]
    finally:
        cmd.close()
        for w in writers.values():
            w.close()
    frames = [f for _, f in got]
    assert t_first is not None, "central never reached mode track"
    assert all(isinstance(f, CommandFrame) and f.src == "central" for f in frames)
    # rate: one command per Ts (the first ones may wait for the reader to open)
    dt = np.diff([f.t_send for f in frames[:-1]])
    assert np.median(dt) == pytest.approx(0.048, abs=0.004)
    assert len(frames) >= 0.8 * DURATION_S / 0.048
    fed = [f for t, f in got if t_first <= t < t_first + FEED_S - 0.1]
    assert fed and all(f.mode == "track" for f in fed)
    # the beam is held at the start until the head has stayed in tolerance for settle_s (1 s)
    assert fed[0].beam_hold and not fed[-1].beam_hold
    # the default (adaptive) filter starts at the first camera's track and converges to the
    # two cameras' mean; the reference is the first fused depth, then held
    assert all(700.0 - 1e-6 <= f.est_mm <= 701.0 + 1e-6 for f in fed)
    assert all(f.est_mm == pytest.approx(700.5, abs=0.2) for f in fed[len(fed) // 2 :])
    assert all(f.ref_mm == pytest.approx(fed[0].ref_mm) for f in fed)
    assert fed[0].ref_mm == pytest.approx(700.5, abs=0.5)
    assert all(f.t_capture < f.t_send for f in fed)
    late = [f for t, f in got if t > t_first + FEED_S + 0.6]
    assert late and all(f.mode == "hold" and f.beam_hold and f.u_mA == 0.0 for f in late)
    assert frames[-1].mode == "hold"  # the final hold on stop
    st = read_status(tmp_path)["central"]
    assert st["state"] == "stopped" and st["frames"]["kinect_v2"] > 0
    assert st["rejected"] == {"track.xbox360": 0, "track.kinect_v2": 0}
    assert st["tick_overruns"] >= 0 and st["commands_sent"] == len(frames)


def test_central_refuses_an_unknown_fusion_method(tmp_path, central):
    p = central("--fusion", "magic")
    assert p.wait(timeout=20) == 78
    assert b"'magic'" in p.stderr.read()


def test_status_fields_are_built_only_when_the_file_is_due(tmp_path, monkeypatch):
    """Central's ~20 status fields (the fuser's diagnostics among them) are built once a
    status period, not on every wake-up of the loop."""
    from fusion_svc.central import loop
    from fusion_svc.config import load_config

    cfg = load_config(None)
    core = loop.build_core(cfg)
    lp = loop._Loop(core, cfg, str(tmp_path))
    built = []
    diagnostics = core.fuser.diagnostics
    monkeypatch.setattr(core.fuser, "diagnostics", lambda: built.append(1) or diagnostics())
    try:
        t0 = time.monotonic()
        lp.write_status(t0)  # the first write is due
        for k in range(1, 24):  # 23 wake-ups within the period
            lp.write_status(t0 + 0.04 * k)
        assert len(built) == 1
        lp.write_status(t0 + 1.01)  # the next period
        assert len(built) == 2
        lp.write_status(t0 + 1.02, force=True)  # forced (stop): always
        assert len(built) == 3
        assert read_status(tmp_path)["central"]["noise_R_mm2"] == {}
    finally:
        lp.writer.close()
        for r in lp.readers.values():
            r.close()
