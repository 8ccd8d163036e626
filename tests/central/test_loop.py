"""The central process on real pipes: command rate, track while fed, hold after a timeout;
set-points from `fusion-svc setpoint` accepted and refused."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import pytest

from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.status import read_status
from fusion_svc.wire import ActuatorFrame, BeamFrame, CommandFrame, TrackFrame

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


def _applied(w: FifoWriter, u: float) -> ActuatorFrame:
    """What an actuator applying ``u`` (mA) says on its pipe."""
    return ActuatorFrame(
        src="actuator",
        seq=w.next_seq,
        t_send=time.monotonic(),
        state="track",
        inlet_mA=max(u, 0.0),
        outlet_mA=max(-u, 0.0),
    )


def test_central_commands_at_ts_tracks_then_holds(tmp_path, central):
    cmd = FifoReader(tmp_path / "command")
    beam = FifoReader(tmp_path / "beam")
    act = FifoWriter(tmp_path / "actuator", tap=False)  # an actuator answering each command
    writers = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    proc = central()
    got: list[tuple[float, CommandFrame]] = []
    permits: list[BeamFrame] = []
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
                act.send(_applied(act, f.u_mA))
                if t_first is None and f.mode == "track":
                    t_first = now
            permits += beam.read()
            time.sleep(0.005)
        got += [(time.monotonic(), f) for f in cmd.read()]
        permits += beam.read()
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode()[-2000:]
    finally:
        cmd.close()
        beam.close()
        act.close()
        for w in writers.values():
            w.close()
    frames = [f for _, f in got]
    assert t_first is not None, "central never reached mode track"
    assert all(isinstance(f, CommandFrame) and f.src == "central" for f in frames)
    # rate: one command per Ts on average (the first ones may wait for the reader to open;
    # each tick may wait up to central.align_wait_s for a frame, so single periods vary)
    dt = np.diff([f.t_send for f in frames[:-1]])
    assert np.mean(dt[2:]) == pytest.approx(0.048, abs=0.004)
    assert dt[2:].max() < 0.048 + 0.02 + 0.03  # never later than the wait (and a slow wake-up)
    assert len(frames) >= 0.8 * DURATION_S / 0.048
    fed = [f for t, f in got if t_first <= t < t_first + FEED_S - 0.1]
    assert fed and all(f.mode == "track" for f in fed)
    # the beam is held at the start until the head has stayed in tolerance for settle_s (1 s)
    assert fed[0].beam_hold and not fed[-1].beam_hold
    # one beam frame per command, the same verdict; startup first, then the permit
    assert [p.seq for p in permits] == list(range(len(permits)))
    assert abs(len(permits) - len(frames)) <= 2
    by_seq = {f.seq: f for f in frames}
    assert all(by_seq[p.seq].beam_hold != p.permit for p in permits[:-1] if p.seq in by_seq)
    assert not permits[0].permit and permits[0].reason in ("actuator", "startup", "no_camera")
    assert any(p.permit for p in permits)
    assert not permits[-1].permit and permits[-1].reason == "stopping"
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
    assert st["rejected"] == {
        "track.xbox360": 0,
        "track.kinect_v2": 0,
        "setpoint": 0,
        "actuator": 0,
    }
    assert (st["setpoints_accepted"], st["setpoints_refused"]) == (0, 0)
    assert st["commands_sent"] == len(frames) and st["actuator"]["frames"] > 0
    # every period is a tick or an overrun: none lost, none invented (t_send's are the ticks)
    periods = round((frames[-2].t_send - frames[0].t_send) / 0.048)
    assert st["ticks"] + st["tick_overruns"] == pytest.approx(periods + 1, abs=2)
    assert st["ticks"] == len(frames) - 1  # the final hold is no tick


def _gaps_after_frames(
    tmp_path, central, align_s: float, *, pair_s: float | None = None
) -> tuple[list[float], dict, list[float]]:
    """Feed one camera at 30 Hz for 2.5 s (with ``pair_s``: the second camera too, each of
    its frames ``pair_s`` after the first's, the same phase) into a central whose ticks wait
    up to ``align_s`` for frames; return, per track command, how long after the newest frame
    sent before it the command went out (s), central's final status, and per track command
    the age of its oldest frame (``t_send − t_capture``, s)."""
    cfg = tmp_path / f"align-{align_s}-{pair_s}.toml"
    cfg.write_text(f"[central]\nalign_wait_s = {align_s}\n")
    d = tmp_path / f"set-{align_s}-{pair_s}"
    d.mkdir()
    cmd = FifoReader(d / "command")
    act = FifoWriter(d / "actuator", tap=False)
    w = FifoWriter(d / "track.xbox360", tap=False)
    w2 = FifoWriter(d / "track.kinect_v2", tap=False)
    p = subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", "central", "--fifo-dir", str(d)]
        + ["--duration", "2.5", "--config", str(cfg)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    sent: list[float] = []
    gaps: list[float] = []
    ages: list[float] = []
    second = None  # when the second camera's frame of the pair is due
    try:
        t_end = time.monotonic() + 20.0
        next_feed = 0.0
        while p.poll() is None and time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_feed:
                w.send(_frame(w, "xbox360", now, 700.0))
                sent.append(now)
                next_feed = now + 1 / 30
                second = None if pair_s is None else now + pair_s
            if second is not None and now >= second:
                w2.send(_frame(w2, "kinect_v2", now, 700.0))
                sent.append(now)
                second = None
            for f in cmd.read():
                act.send(_applied(act, f.u_mA))
                before = [t for t in sent if t <= f.t_send]
                if f.mode == "track" and before:
                    gaps.append(f.t_send - before[-1])
                    ages.append(f.t_send - f.t_capture)
            time.sleep(0.001)
        assert p.wait(timeout=10) == 0, p.stderr.read().decode()[-2000:]
    finally:
        p.stderr.close()
        for x in (cmd, act, w, w2):
            x.close()
    return gaps, read_status(d)["central"], ages


def test_a_due_tick_waits_for_the_next_frame(tmp_path, central):
    """With ``central.align_wait_s`` a due tick runs as soon as a camera frame is in (the
    command goes out on a fresh estimate); with 0 it runs on the grid, whatever the frames'
    age. Fails when the loop stops waiting for a frame."""
    aligned, st_a, _ = _gaps_after_frames(tmp_path, central, 0.024)
    fixed, st_f, _ = _gaps_after_frames(tmp_path, central, 0.0)
    assert len(aligned) > 20 and len(fixed) > 20
    # 30 Hz frames, a wait of up to 24 ms: most ticks (≈ 24/33) find a frame in time
    assert st_a["ticks_on_frame"] >= 0.5 * st_a["ticks"]
    assert st_f["ticks_on_frame"] == 0
    # on the grid the newest frame is 0..33 ms old (≈ 16 ms at the median); aligned ~ a wake-up
    assert np.median(aligned) < 0.5 * np.median(fixed)
    for st in (st_a, st_f):
        assert st["ticks"] + st["tick_overruns"] == pytest.approx(2.5 / 0.048, abs=4)


def test_a_due_tick_waits_for_every_sending_camera(tmp_path, central):
    """Two cameras in the same phase (the second's frame 5 ms after the first's): the tick
    waits for both, so the oldest frame behind a command is this pair's, not the previous
    one (which ticking on the first frame of a pair would fuse: a frame period older).
    Fails when the tick runs on the first camera's frame."""
    _, st, ages = _gaps_after_frames(tmp_path, central, 0.024, pair_s=0.005)
    assert len(ages) > 20 and st["ticks_on_frame"] >= 0.5 * st["ticks"]
    # t_capture is 20 ms before each frame's send: this pair's first frame is ≈ 25 ms old
    # when the second is in; the previous pair's would be ≈ 58 ms old
    assert np.median(ages) < 0.020 + 0.005 + 0.012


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
        for r in (*lp.readers.values(), lp.setpoint_reader):
            r.close()


def test_setpoint_command_moves_centrals_set_point_and_a_too_big_step_is_refused(tmp_path, central):
    """`fusion-svc setpoint 695` → the commands' ref_mm is 695; `--by -50` (645 mm: beyond
    the 20 mm step and the travel) → refused, the set-point stays, central counts it."""
    cmd = FifoReader(tmp_path / "command")
    writers = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    proc = central("--duration", "30")
    clis: list[subprocess.Popen] = []

    def setpoint(*args: str) -> subprocess.Popen:
        p = subprocess.Popen(
            [sys.executable, "-m", "fusion_svc", "setpoint", *args]
            + ["--fifo-dir", str(tmp_path), "--wait", "5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        clis.append(p)
        return p

    got: list[tuple[str, CommandFrame]] = []  # (phase, frame)
    phase, done = "start", {}
    deadline = time.monotonic() + 40.0
    next_feed = 0.0
    try:
        while proc.poll() is None and time.monotonic() < deadline and phase != "end":
            now = time.monotonic()
            if now >= next_feed:  # keep the cameras alive throughout: central stays in track
                for s, w in writers.items():
                    w.send(_frame(w, s, now, 700.0 if s == "xbox360" else 701.0))
                next_feed = now + 1 / 30
            got += [(phase, f) for f in cmd.read()]
            if phase == "start" and any(f.mode == "track" for _, f in got):
                absolute, phase = setpoint("695"), "absolute"
            elif phase == "absolute" and absolute.poll() is not None:
                done["absolute"] = (absolute.returncode, *absolute.communicate())
                relative, phase = setpoint("--by", "-50"), "relative"
            elif phase == "relative" and relative.poll() is not None:
                done["relative"] = (relative.returncode, *relative.communicate())
                phase, t_end = "after", now + 0.5
            elif phase == "after" and now >= t_end:
                phase = "end"
            time.sleep(0.005)
        assert phase == "end", f"stuck in phase {phase}; central: {proc.poll()}"
        proc.terminate()
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode()[-2000:]
    finally:
        cmd.close()
        for w in writers.values():
            w.close()
        for p in clis:
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=10)
    rc, out, err = done["absolute"]
    assert rc == 0 and "accepted: central's set-point is now 695.0 mm" in out, (out, err)
    rc, out, err = done["relative"]
    assert rc == 1 and out.startswith("refused: set-point -50 mm from setpoint refused"), (out, err)
    assert "645 mm is outside the bladder's travel" in out and "largest step, 20 mm" in out
    tracked = [f for ph, f in got if f.mode == "track"]
    first = [f for ph, f in got if ph in ("start", "absolute") and f.mode == "track"]
    assert first[0].ref_mm == pytest.approx(700.5, abs=0.5)
    assert tracked[-1].ref_mm == 695.0  # held after the refusal, not clipped toward 645
    assert all(f.ref_mm == 695.0 for ph, f in got if ph in ("relative", "after"))
    st = read_status(tmp_path)["central"]
    assert (st["setpoints_accepted"], st["setpoints_refused"]) == (1, 1)
    assert st["setpoint_last_mm"] == 695.0 and "largest step" in st["setpoint_last_refusal"]
    assert st["rejected"]["setpoint"] == 0


def test_setpoint_frames_are_applied_in_order_and_stale_or_foreign_ones_refused(
    tmp_path, track, caplog
):
    """The loop's side, in process: each frame on ``setpoint`` is applied oldest first
    (relative ones compose), a stale or future-stamped one is refused, another frame type is
    counted as foreign, and refusals are logged rate-limited but all counted."""
    from fusion_svc.central import loop
    from fusion_svc.config import load_config
    from fusion_svc.wire import SetpointFrame

    cfg = load_config(None)
    lp = loop._Loop(loop.build_core(cfg), cfg, str(tmp_path))
    w = FifoWriter(tmp_path / "setpoint", tap=False)

    def send(now: float, age: float = 0.0, **kw) -> None:
        assert w.send(SetpointFrame(src="test", seq=w.next_seq, t_send=now - age, **kw))

    try:
        now = time.monotonic()
        for s in ("xbox360", "kinect_v2"):
            lp.core.add(track(s, now - 0.02, (700.0, 0.0), seq=0))
        assert lp.core.tick(now).ref_mm == pytest.approx(700.0)
        send(now, ref_mm=695.0)
        send(now, by_mm=-10.0)
        send(now, by_mm=+25.0)  # 710 mm: 25 mm from 685
        send(now, age=1.5, by_mm=+1.0)  # sent 1.5 s ago: stale
        send(now, age=-0.5, by_mm=+1.0)  # stamped 0.5 s ahead
        with caplog.at_level("INFO", logger="fusion_svc.central.loop"):
            lp.drain_setpoints(now)
        assert (lp.setpoints_accepted, lp.setpoints_refused) == (2, 3)
        assert lp.setpoint_last_mm == 685.0 and lp.core.tick(now + 0.05).ref_mm == 685.0
        assert "stale, sent -0.50 s ago" in lp.setpoint_last_refusal
        warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
        assert len(warnings) == 1 and "largest step, 20 mm" in warnings[0]  # rate-limited
        accepted = [r.getMessage() for r in caplog.records if r.levelname == "INFO"]
        assert len(accepted) == 2 and "the set-point is now 685 mm" in accepted[1]
        w.send(CommandFrame("x", w.next_seq, now, now, 0.0, "hold", True, 700.0, 700.0))
        lp.drain_setpoints(now)
        assert lp.foreign["setpoint"] == 1 and lp.setpoints_refused == 3
        lp.write_status(now)
        st = read_status(tmp_path)["central"]
        assert (st["setpoints_accepted"], st["setpoints_refused"]) == (2, 3)
        assert st["foreign_frames"]["setpoint"] == 1
    finally:
        w.close()
        lp.writer.close()
        for r in (*lp.readers.values(), lp.setpoint_reader):
            r.close()


def test_a_script_dropped_at_the_first_fused_depth_is_reported(tmp_path, track, caplog):
    """With the base unknown at start-up, a script that leaves the travel from the actual first
    fused depth is dropped there, logged and counted as a refused set-point."""
    from fusion_svc.central import loop
    from fusion_svc.config import load_config

    cfg = load_config(None)
    lp = loop._Loop(loop.build_core(cfg, ref_script="5:+10"), cfg, str(tmp_path))
    try:
        now = time.monotonic()
        for s in ("xbox360", "kinect_v2"):
            lp.core.add(track(s, now - 0.02, (738.0, 0.0), seq=0))
        lp.core.tick(now)
        with caplog.at_level("WARNING", logger="fusion_svc.central.loop"):
            lp.check_script(now)
            lp.check_script(now + 0.05)  # reported once
        assert lp.setpoints_refused == 1 and "--ref-script dropped" in lp.setpoint_last_refusal
        assert len(caplog.records) == 1
        assert re.search(r"'5:10': set-point 74\d.* mm is outside", caplog.records[0].getMessage())
        assert lp.core.tick(now + 6.0).ref_mm == lp.core.reference.base_mm  # held, not moved
    finally:
        lp.writer.close()
        for r in (*lp.readers.values(), lp.setpoint_reader):
            r.close()


def test_a_killed_central_resumes_its_set_point_without_a_current_jump(tmp_path, central):
    """`kill -9` of central while it holds a set-point from the pipe; the next central finds
    the saved state fresh: the same set-point (not the first fused depth, not a replayed
    script), and its first command within 5 mA of the current the actuator reports applying
    (its frames on the actuator pipe). A clean stop removes the state: the one after that
    starts afresh."""
    import json
    import os
    import signal

    from fusion_svc.model import PUBLISHED
    from fusion_svc.wire import ActuatorFrame, SetpointFrame

    writers = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    cmd = FifoReader(tmp_path / "command")
    sp = FifoWriter(tmp_path / "setpoint", tap=False)
    state = tmp_path / "central.state.json"
    act = FifoWriter(tmp_path / "actuator", tap=False)
    applied = None  # what the test's "actuator" says it applies; None: it sends nothing

    def feed_until(proc, stop, depth=700.0, limit=20.0):
        got, deadline, next_feed = [], time.monotonic() + limit, 0.0
        while proc.poll() is None and time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_feed:
                for s, w in writers.items():
                    w.send(_frame(w, s, now, depth))
                if applied is not None:
                    act.send(
                        ActuatorFrame(
                            src="test",
                            seq=act.next_seq,
                            t_send=now,
                            state="hold",
                            inlet_mA=applied,
                            outlet_mA=0.0,
                        )
                    )
                next_feed = now + 1 / 30
            got += cmd.read()
            if stop(got):
                break
            time.sleep(0.005)
        return got

    try:
        first = central("--duration", "60", "--ref-script", "0:-5")
        got = feed_until(first, lambda g: any(f.mode == "track" for f in g))
        assert sp.send(SetpointFrame(src="test", seq=0, t_send=time.monotonic(), ref_mm=697.0))
        got = feed_until(first, lambda g: sum(f.ref_mm == 697.0 for f in g) > 25)
        assert state.exists()
        last = [f for f in got if f.mode == "track"][-1]
        os.kill(first.pid, signal.SIGKILL)
        first.wait(timeout=10)
        assert state.exists()  # a killed central leaves its state
        saved = json.loads(state.read_text())
        # its refit's gain (1: the sim plant is the model) and the model it is relative to
        assert saved["model_gain"] == 1.0 and saved["model_id"] == PUBLISHED.fingerprint()
        # as if its refit had adopted a gain on a weak plant: the next central resumes it
        state.write_text(json.dumps(saved | {"model_gain": 0.31}))
        # the actuator, still running, reports what it applies (its frames, every 1/30 s here)
        applied = last.u_mA + 3.0
        cmd.read()
        second = central("--duration", "3", "--ref-script", "0:-5")
        got = feed_until(second, lambda g: any(f.mode == "track" for f in g), depth=704.0)
        track = [f for f in got if f.mode == "track"]
        assert track[0].ref_mm == pytest.approx(697.0)  # resumed: not 704, nor 704 − 5
        assert abs(track[0].u_mA - applied) <= 5.0
        assert second.wait(timeout=15) == 0
        status = read_status(tmp_path)["central"]
        assert status["resumed"].startswith("resumed a state saved")
        assert "the refitted model gain ×0.31" in status["resumed"]
        assert status["model_gain"] == 0.31
        assert not state.exists()  # a clean stop: the next central starts afresh
    finally:
        cmd.close()
        sp.close()
        act.close()
        for w in writers.values():
            w.close()


def test_a_future_dated_frame_cannot_keep_a_silent_camera_healthy(tmp_path):
    """One frame stamped an hour ahead used to become the camera's "newest": every genuine
    frame after it looked late, and the camera stayed healthy long after it fell silent. Now
    such a frame (and one older than the sensor timeout) is refused and counted."""
    from fusion_svc.central import loop
    from fusion_svc.config import load_config

    cfg = load_config(None)
    lp = loop._Loop(loop.build_core(cfg), cfg, str(tmp_path))
    w = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    try:
        now = time.monotonic()
        future = _frame(w["xbox360"], "xbox360", now + 3600.0, 700.0)
        old = _frame(w["xbox360"], "xbox360", now - 5.0, 700.0)
        assert w["xbox360"].send(future) and w["xbox360"].send(old)
        for s in ("xbox360", "kinect_v2"):  # then genuine frames of both cameras
            assert w[s].send(_frame(w[s], s, now, 700.0))
            lp.drain(s, now)
        assert lp.time_refused == {"xbox360": 2, "kinect_v2": 0}
        assert lp.core.tick(now).mode == "track"
        # both cameras fall silent: past the timeout the loop holds, naming both
        t = lp.core.tick(now + 0.6)
        assert t.mode == "hold" and "xbox360 silent" in t.reason and "kinect_v2 silent" in t.reason
    finally:
        for x in (*w.values(), lp.writer, *lp.readers.values(), lp.setpoint_reader):
            x.close()


def test_a_slow_tick_is_counted_as_the_overruns_it_caused(tmp_path, monkeypatch):
    """On a simulated clock: one tick that takes 0.15 s (3.1 periods) makes the next deadline
    already past: that one runs late and the two whole periods lost are overruns, not ticks."""
    import types

    from fusion_svc.central import loop
    from fusion_svc.config import load_config

    clock = types.SimpleNamespace(t=1000.0)

    def select(r, w, x, timeout):
        clock.t += timeout
        return [], [], []

    monkeypatch.setattr(loop, "time", types.SimpleNamespace(monotonic=lambda: clock.t))
    monkeypatch.setattr(loop, "select", types.SimpleNamespace(select=select))
    cfg = load_config(None)
    lp = loop._Loop(loop.build_core(cfg), cfg, str(tmp_path))
    tick = lp.core.tick
    calls = []

    def slow_tick(now, **kw):
        calls.append(now)
        if len(calls) == 5:
            clock.t += 0.15
        return tick(now, **kw)

    monkeypatch.setattr(lp.core, "tick", slow_tick)
    lp.run(types.SimpleNamespace(should_stop=bool), 1.0)
    assert lp.overruns == 2
    assert lp.ticks == len(calls) and lp.ticks + lp.overruns == int(1.0 / 0.048)
    assert calls[5] == pytest.approx(calls[4] + 0.15)  # the late one runs at once


def test_an_actuator_in_fault_holds_the_controller_and_the_beam(tmp_path):
    """The actuator's frame says `fault` (its valves forced closed): central's tick is a hold
    with code `actuator`, the beam is held, and the LQI integrator does not move (no wind-up
    against valves that do not move); once the actuator applies again, central tracks."""
    from fusion_svc.central import loop
    from fusion_svc.config import load_config
    from fusion_svc.wire import ActuatorFrame

    cfg = load_config(None)
    lp = loop._Loop(loop.build_core(cfg), cfg, str(tmp_path))
    w = {s: FifoWriter(tmp_path / f"track.{s}", tap=False) for s in ("xbox360", "kinect_v2")}
    beam = FifoReader(tmp_path / "beam")
    try:
        now = time.monotonic()

        def tick(t, state, depth=705.0):
            for s in ("xbox360", "kinect_v2"):
                assert w[s].send(_frame(w[s], s, t, depth))
            inlet = None if state == "fault" else 100.0
            lp.interlock.actuator.add(
                ActuatorFrame("actuator", 0, t, state, inlet, 0.0, "link lost"), t
            )
            return lp.control_tick(t)

        assert tick(now, "track").mode == "track"
        for k in range(1, 5):
            tick(now + 0.048 * k, "track")
        z0 = lp.core.control_state.inner.z_ms
        held = [tick(now + 0.048 * (5 + k), "fault") for k in range(10)]
        assert {t.mode for t in held} == {"hold"} and {t.code for t in held} == {"actuator"}
        assert (
            lp.core.control_state.inner.z_ms == z0
        )  # the integrator held (705 mm vs 700: it would move)
        frames = beam.read()
        assert frames and frames[-1].permit is False and frames[-1].reason == "actuator"
        assert tick(now + 0.048 * 16, "track").mode == "track"
    finally:
        for x in (*w.values(), lp.writer, *lp.readers.values(), lp.setpoint_reader, beam):
            x.close()
        lp.interlock.close()
