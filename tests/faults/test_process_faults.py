"""Fault suite, processes: a storm of tracker kills, then central, the actuator and the
supervisor itself killed — each on the simulated set (``up --sim``), asserted from the taps, the
sim world (the valves' currents) and the status files.
"""

from __future__ import annotations

import os
import random
import signal
import time

import numpy as np
import pytest

from fusion_svc.sim.world import WorldReader, world_path
from tests.faults.simset import SimSet

pytestmark = [pytest.mark.slow, pytest.mark.faults]

TS_S = 0.048  # central's control period (the default config)
SENSORS = ("xbox360", "kinect_v2")


def pid_alive(pid: int) -> bool:
    """Running (a zombie left to a non-reaping init counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def _started(s: SimSet) -> None:
    ok = s.pump(60, lambda: sum(f["mode"] == "track" for _, f in s.frames["command"]) > 40)
    assert ok, "the set never reached track mode"


def _new_frame_after(s: SimSet, sensor: str, t_kill: float, seq_before: int) -> float | None:
    """Arrival time of the restarted tracker's first frame (its seq starts again), or None."""
    for a, f in s.frames[f"track.{sensor}"]:
        if a > t_kill and f["seq"] < seq_before:
            return a
    return None


def test_a_storm_of_tracker_kills_leaves_the_loop_commanding(tmp_path):
    """20 random ``kill -9`` of the trackers in about 2 min: each is back (a new frame) within
    2 s, central never stops commanding for more than 2 periods, the fused depth never jumps
    by more than 1 mm from one command to the next (issue 14)."""
    cfg = tmp_path / "storm.toml"
    # 20 kills in 2 min is ~5 per tracker per minute, the supervisor's crash-loop bound:
    # this run is a deliberate storm, not a crash loop
    cfg.write_text("[supervisor]\nmax_crashes = 40\n")
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(
        fifo,
        tmp_path / "logs",
        duration_s=400,
        taps=("command", "track.xbox360", "track.kinect_v2"),
        config=cfg,
    )
    rng = random.Random(2026)
    backs: list[float] = []
    kill_times: list[float] = []
    try:
        _started(s)
        t_storm = time.monotonic()
        for _ in range(20):
            sensor = rng.choice(SENSORS)
            name = f"tracker.{sensor}"
            seq_before = s.frames[f"track.{sensor}"][-1][1]["seq"]
            pid = s.pids()[name]
            t_kill = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            kill_times.append(t_kill)
            back = s.pump(
                10.0,
                lambda sensor=sensor, t_kill=t_kill, seq_before=seq_before: (
                    _new_frame_after(s, sensor, t_kill, seq_before) is not None
                ),
            )
            assert back, f"{name} not back 10 s after kill -9"
            backs.append(_new_frame_after(s, sensor, t_kill, seq_before) - t_kill)
            s.pump(rng.uniform(2.5, 5.0))
        storm_s = time.monotonic() - t_storm
        cmds = s.since("command", t_storm)
    finally:
        s.stop()
        s.kill_all()
    print(
        f"\n20 kills in {storm_s:.0f} s; back after median {np.median(backs):.2f} s, "
        f"max {max(backs):.2f} s"
    )
    est = np.array([f["est_mm"] for f in cmds if f["mode"] == "track"])
    ts = np.array([f["t_send"] for f in cmds if f["mode"] == "track"])
    # printed before any assertion, so that a run failing on a timing bound still says them
    for i in np.argsort(-np.abs(np.diff(est)))[:3]:  # the largest, beside the kills near them
        near = [round(k - ts[i + 1], 2) for k in kill_times if abs(k - ts[i + 1]) < 3]
        print(f"fused depth jump {est[i + 1] - est[i]:+.3f} mm; kills at {near} s from it")
    assert max(backs) <= 2.0, f"a tracker took {max(backs):.2f} s to send again"
    t_send = np.array([f["t_send"] for f in cmds])
    gaps = np.diff(t_send)
    assert gaps.max() <= 2 * TS_S + 0.005, f"command gap {gaps.max() * 1000:.0f} ms"
    assert len(est) > 0.9 * len(cmds), "central left track mode during the storm"
    # issue 14: ≤ 1 mm. Unblended, the largest jumps (0.7–1.05 mm) came when a camera left the
    # fusion and the depth moved to the other's estimate (they differ by their slow errors);
    # central.fusion_blend_s (central/fusion/blend.py) fades that step out. What is left is
    # one camera's noise through the filter (~0.6 mm at a 3σ measurement); docs/limits.md
    assert np.abs(np.diff(est)).max() <= 1.0, "the fused depth jumped by more than 1 mm"


def _valves_closed_after(world: WorldReader, t0: float, limit_s: float) -> float | None:
    """Seconds from ``t0`` until the sim valves read 0 mA both, polled every ms; None."""
    while time.monotonic() - t0 < limit_s:
        w = world.read()
        if w is not None and w.inlet_mA == 0.0 and w.outlet_mA == 0.0:
            return time.monotonic() - t0
        time.sleep(0.001)
    return None


def test_central_killed_valves_closed_by_the_watchdog_then_the_set_recovers(tmp_path):
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(fifo, tmp_path / "logs", duration_s=200, taps=("command",), beam=True)
    world = WorldReader(world_path(fifo))
    try:
        _started(s)
        assert s.pump(30, lambda: s.watch.state(time.monotonic())[0]), "no beam permit"
        # the valves are open at rest (the inlet holds the head up)
        w = world.read()
        assert w is not None and w.inlet_mA + w.outlet_mA > 0.0
        central = s.pids()["central"]
        t_kill = time.monotonic()
        os.kill(central, signal.SIGKILL)
        lost = s.permit_lost_after(t_kill, 1.0)
        closed = _valves_closed_after(world, t_kill, 2.0)
        print(f"\ncentral killed -> permit lost after {lost} s, valves closed after {closed} s")
        assert lost is not None and lost <= 0.1, lost
        assert closed is not None and closed <= 0.25 + 0.03, closed
        back = s.pump(30, lambda: any(f["mode"] == "track" for f in s.since("command", t_kill)))
        assert back, "central did not come back to track mode"
        assert not pid_alive(central)
    finally:
        world.close()
        s.stop()
        s.kill_all()


def test_actuator_killed_the_permit_is_lost_within_100_ms(tmp_path):
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(fifo, tmp_path / "logs", duration_s=200, taps=("command",), beam=True)
    try:
        _started(s)
        assert s.pump(30, lambda: s.watch.state(time.monotonic())[0]), "no beam permit"
        actuator = s.pids()["actuator"]
        t_kill = time.monotonic()
        os.kill(actuator, signal.SIGKILL)
        lost = s.permit_lost_after(t_kill, 2.0)
        print(
            f"\nactuator killed -> permit lost after {lost} s ({s.watch.state(time.monotonic())})"
        )
        assert lost is not None and lost <= 0.1, lost
        # the supervisor restarts it; the permit comes back once the head is settled again
        assert s.pump(40, lambda: s.watch.state(time.monotonic())[0]), "the permit never came back"
    finally:
        s.stop()
        s.kill_all()


def test_myrio_link_cut_the_actuator_faults_and_the_permit_is_lost(tmp_path):
    """The sim backend's link-cut flag stands for a cut myRIO link (nothing reaches the plant,
    `applied` unknown): the actuator goes to `fault`, central holds the beam (reason
    `actuator`), and both recover when the link is back."""
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(fifo, tmp_path / "logs", duration_s=200, taps=("command", "actuator"), beam=True)
    try:
        _started(s)
        assert s.pump(30, lambda: s.watch.state(time.monotonic())[0]), "no beam permit"
        cut = fifo / "sim-link-cut"
        t_cut = time.monotonic()
        cut.touch()
        lost = s.permit_lost_after(t_cut, 2.0)
        faulted = s.pump(
            2.0, lambda: any(f["state"] == "fault" for f in s.since("actuator", t_cut))
        )
        print(f"\nlink cut -> permit lost after {lost} s; {s.watch.state(time.monotonic())}")
        assert faulted, "the actuator never reported fault"
        assert lost is not None and lost <= 0.25, lost
        assert s.watch.state(time.monotonic())[1] == "actuator"
        cut.unlink()
        assert s.pump(40, lambda: s.watch.state(time.monotonic())[0]), "no permit after the link"
    finally:
        s.stop()
        s.kill_all()


def test_supervisor_killed_every_child_goes_and_the_valves_close(tmp_path):
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o700)
    s = SimSet(fifo, tmp_path / "logs", duration_s=200, taps=("command",))
    world = WorldReader(world_path(fifo))
    try:
        _started(s)
        children = {n: p for n, p in s.pids().items() if p}
        assert set(children) == {"actuator", "central", "tracker.xbox360", "tracker.kinect_v2"}
        t_kill = time.monotonic()
        s.proc.kill()
        s.proc.wait()
        closed = _valves_closed_after(world, t_kill, 5.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(pid_alive(p) for p in children.values()):
            time.sleep(0.02)
        alive = [n for n, p in children.items() if pid_alive(p)]
        print(f"\nsupervisor killed -> valves closed after {closed}; alive after 5 s: {alive}")
        assert not alive, f"children outlived the supervisor: {alive}"
        assert closed is not None, "the valves stayed open after the supervisor was killed"
    finally:
        world.close()
        s.stop()
        s.kill_all()
