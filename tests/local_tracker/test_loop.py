"""Tests of the tracker process (fusion_svc/local_tracker/loop.py)."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fusion_svc import wire
from fusion_svc.local_tracker.detect import Detection
from fusion_svc.local_tracker.kf import TrackState
from fusion_svc.local_tracker.loop import NO_TRACK_VAR, RateMeter, track_frame
from fusion_svc.local_tracker.pipeline import Step
from fusion_svc.local_tracker.state import Phase
from fusion_svc.pipes import FifoReader, pipe_path
from fusion_svc.sim.world import WorldState, WorldWriter, world_path

ROOT = Path(__file__).resolve().parents[2]


def _step(track, *, z=None, updated=False, det=None, state="tracking"):
    return Step(1.5, det, z, track, Phase(state, 0.0, 1.0), updated, 1.0, 0.1, 0.1)


def test_track_frame_before_the_first_measurement_is_unusable():
    f = track_frame(
        _step(None, state="warming_up"),
        sensor="xbox360",
        src="tracker.xbox360",
        seq=0,
        t_send=2.0,
        R=70.0,
        fps=30.0,
        detector="cpu",
    )
    assert f.x == (0.0, 0.0) and f.P[0][0] == NO_TRACK_VAR and f.K is None and f.z is None
    assert wire.from_map(__import__("msgpack").unpackb(wire.encode(f))) == f


def test_track_frame_carries_update_gain_face_and_z():
    s = TrackState((701.0, 2.0), ((50.0, 10.0), (10.0, 900.0)), 1.5, K=(0.5, 3.0), y=2.0, S=120.0)
    det = Detection((10, 20, 90, 90), ((30.0, 40.0),), "roi", 3.0)
    f = track_frame(
        _step(s, z=703.0, updated=True, det=det),
        sensor="kinect_v2",
        src="tracker.kinect_v2",
        seq=7,
        t_send=2.0,
        R=60.0,
        fps=29.9,
        detector="cpu",
    )
    assert (f.x, f.K, f.z, f.face, f.state, f.t_capture) == (
        (701.0, 2.0),
        (0.5, 3.0),
        703.0,
        (10, 20, 90, 90),
        "tracking",
        1.5,
    )
    # predict-only step of the same state: no gain
    assert (
        track_frame(
            _step(s),
            sensor="kinect_v2",
            src="t",
            seq=8,
            t_send=2.0,
            R=60.0,
            fps=29.9,
            detector="cpu",
        ).K
        is None
    )


def test_track_frame_of_a_lost_step_is_valid_at_its_capture_time():
    s = TrackState((700.0, 6.0), ((50.0, 10.0), (10.0, 900.0)), 1.5)
    f = track_frame(
        _step(s, state="lost"),
        sensor="xbox360",
        src="t",
        seq=1,
        t_send=2.0,
        R=70.0,
        fps=30.0,
        detector="cpu",
    )
    assert f.t_capture == s.t and f.x == s.x and f.state == "lost"
    stale = dataclasses.replace(s, t=1.0)  # a stale state stamped with a newer time
    with pytest.raises(ValueError, match=r"the track is at t = 1\.0 s"):
        track_frame(
            _step(stale, state="lost"),
            sensor="xbox360",
            src="t",
            seq=1,
            t_send=2.0,
            R=70.0,
            fps=30.0,
            detector="cpu",
        )


def test_rate_meter():
    m = RateMeter()
    for i in range(50):
        m.add(i / 30.0)
    assert m.fps == pytest.approx(30.0)
    assert RateMeter().fps == 0.0


@pytest.fixture
def tracker_child(tmp_path):
    procs = []

    def start(*args):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(
            [sys.executable, "-m", "fusion_svc", "tracker", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        procs.append(p)
        return p

    yield start
    for p in procs:
        try:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    p.kill()
        finally:
            p.wait()
            if p.stdout:
                p.stdout.close()


def test_tracker_process_sends_tracking_frames_at_30hz(tmp_path, tracker_child):
    truth = 712.0
    world = WorldWriter(world_path(tmp_path))
    world.write(WorldState(t=time.monotonic(), depth_mm=truth))
    reader = FifoReader(pipe_path(tmp_path, "track.xbox360"))
    frames = []
    try:
        p = tracker_child(
            "--sensor", "xbox360", "--source", "sim", "--fifo-dir", str(tmp_path), "--duration", "4"
        )
        deadline = time.monotonic() + 15
        while p.poll() is None and time.monotonic() < deadline:
            frames += reader.read()
            time.sleep(0.02)
        frames += reader.read()
        out = p.stdout.read().decode()
        assert p.returncode == 0, out
    finally:
        reader.close()
        world.close()
    assert len(frames) > 60, out
    assert all(f.src == "tracker.xbox360" and f.sensor == "xbox360" for f in frames)
    t = np.array([f.t_capture for f in frames])
    assert 27.0 < (len(t) - 1) / (t[-1] - t[0]) < 31.0
    tracking = [f for f in frames if f.state == "tracking"]
    assert tracking and frames[0].state == "warming_up"
    assert abs(np.mean([f.x[0] for f in tracking]) - truth) < 3.0
    assert [f.seq for f in frames] == list(range(len(frames)))
    status = json.loads((tmp_path / "status" / "tracker.xbox360.json").read_text())
    assert status["state"] == "stopped"  # a clean stop: its last file says so, not "tracking"
    assert status["frames"] > 30 and status["detect_rate"] > 0.9 and "detect" in status["ms"]
    # the sim camera's world reads, counted (a world was there all along: no failure)
    assert status["source_counters"] == {"world_read_failures": 0, "world_missing": 0}


def test_tracker_records_frames_with_save_frames(tmp_path, tracker_child):
    rec = tmp_path / "rec"
    p = tracker_child(
        "--sensor",
        "kinect_v2",
        "--source",
        "sim",
        "--fifo-dir",
        str(tmp_path / "fifo"),
        "--duration",
        "1",
        "--save-frames",
        str(rec),
    )
    out = p.communicate(timeout=20)[0].decode()
    assert p.returncode == 0, out
    index = json.loads((rec / "index.json").read_text())
    assert index["sensor"] == "kinect_v2" and len(index["frames"]) >= 20
    assert len(list(rec.glob("*.npz"))) == len(index["frames"])


#: a tracker whose camera answers once, then stalls (the source raises DeviceError, as
#: FreenectSource does on a timeout); FRAME_BAD frames fail on their own first
_STALLING = """
import sys
import numpy as np
from fusion_svc import cli
from fusion_svc.errors import DeviceError
from fusion_svc.local_tracker import loop
from fusion_svc.local_tracker.capture import RGBDFrame

class Stalling:
    sensor = "xbox360"
    def __init__(self):
        self.reads = 0
    def read(self):
        self.reads += 1
        if self.reads <= 2:  # per-frame failures: time going back is a ValueError
            return RGBDFrame(None, None, 10.0 - self.reads, z_mm=700.0)
        if self.reads == 3:
            return RGBDFrame(None, None, 20.0, z_mm=700.0)
        print("read", self.reads, flush=True)
        raise DeviceError("Kinect 360 (device 0): no frame within 2.0 s (unplugged or stalled?)")
    def close(self):
        print("closed", flush=True)

loop.open_source = lambda *a, **k: Stalling()
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_stalled_camera_ends_the_process_with_exit_1(tmp_path):
    p = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _STALLING,
            "tracker",
            "--sensor",
            "xbox360",
            "--fifo-dir",
            str(tmp_path),
            "--duration",
            "10",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        out = p.communicate(timeout=20)[0].decode()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 1, out
    assert out.count("read ") == 1 and "closed" in out, out  # no retry loop
    assert "no frame within 2.0 s" in out and "skipped a bad frame" in out, out
    # a crash is not a stop: the status file (if one was written) never says "stopped"
    st = tmp_path / "status" / "tracker.xbox360.json"
    assert not st.exists() or json.loads(st.read_text())["state"] != "stopped"


def test_status_fields_are_built_only_when_the_file_is_due(tmp_path, monkeypatch):
    # 12 camera frames, 0.25 s apart, on a clock that moves only when the camera answers: the
    # status file (1 Hz) is due at 3 of them, and its fields are built at those 3 only
    import argparse
    import types

    from fusion_svc.local_tracker import loop
    from fusion_svc.local_tracker.capture import RGBDFrame

    clock = types.SimpleNamespace(t=100.0)

    class Source:
        sensor = "xbox360"
        reads = 0

        def read(self):
            if self.reads == 12:
                return None
            self.reads += 1
            clock.t += 0.25
            return RGBDFrame(None, None, clock.t, z_mm=700.0)  # a measurement-only source

        def close(self):
            pass

    built = []
    write_status = loop._write_status
    monkeypatch.setattr(
        loop,
        "_write_status",
        lambda status, now, *a, **k: (
            built.append((now, k.get("state"))) or write_status(status, now, *a, **k)
        ),
    )
    monkeypatch.setattr(
        loop, "time", types.SimpleNamespace(monotonic=lambda: clock.t, sleep=lambda s: None)
    )
    src = Source()
    monkeypatch.setattr(loop, "open_source", lambda *a, **k: src)
    monkeypatch.setattr(loop, "Lifecycle", lambda: types.SimpleNamespace(should_stop=bool))
    monkeypatch.setattr(loop.cv2, "setNumThreads", lambda n: None)
    frozen = []
    monkeypatch.setattr(loop, "freeze_gc", lambda: frozen.append(src.reads) or 1)
    p = argparse.ArgumentParser()
    loop.add_arguments(p)
    args = p.parse_args(["--sensor", "xbox360", "--source", "fake", "--fifo-dir", str(tmp_path)])
    args.config = None
    assert loop.run(args) == 0
    assert frozen == [1]  # the gc is frozen once, after the first frame went out
    # due at 3 frames, then once more at the clean stop (the end of the stream): "stopped"
    assert built == [(100.25, None), (101.25, None), (102.25, None), (103.0, "stopped")]
    status = json.loads((tmp_path / "status" / "tracker.xbox360.json").read_text())
    assert status["t_mono"] == 103.0 and status["frames"] == 12 and status["state"] == "stopped"
