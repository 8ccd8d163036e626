"""The whole set under `fusion-svc up --sim`: `kill -9` of central while it holds a set-point.

Issue 13's bumpless restart, through the processes: an operator's set-point arrives through
`fusion-svc setpoint`, central is killed mid-hold, the supervisor restarts it, and the new
central resumes from its persisted state: the same set-point (no replayed script, no
re-latching to wherever the head sank while the valves were closed), and a first command within
5 mA of the current on the valves at that moment (the sim world's valve currents: what the
sim backend applies). Real processes, real pipes,
in a temp pipe directory; ~25 s on a quiet machine (its bounds are generous).
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from fusion_svc.sim.world import WorldReader, world_path
from fusion_svc.status import read_status
from tests.conftest import pid_alive
from tests.faults.simset import SimSet

pytestmark = pytest.mark.slow


def test_kill_9_central_mid_hold_resumes_the_same_set_point_without_a_current_jump(
    fifo_dir, tmp_path
):
    s = SimSet(fifo_dir, tmp_path / "logs", duration_s=150, taps=("command",))
    commands = s.frames["command"]  # (arrival time, frame), filled by s.pump
    try:
        s.pump(60, lambda: sum(c["mode"] == "track" for _, c in commands) > 40)
        track = [c for _, c in commands if c["mode"] == "track"]
        assert len(track) > 40, "the set never reached track mode"
        target = round(track[-1]["ref_mm"] - 3.0, 1)  # a 3 mm raise, well inside the limits
        sp = subprocess.run(
            [
                sys.executable,
                "-m",
                "fusion_svc",
                "setpoint",
                str(target),
                "--fifo-dir",
                str(fifo_dir),
            ],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert sp.returncode == 0, sp.stderr
        # hold: the reference has reached the set-point and stays there for a while
        s.pump(30, lambda: sum(abs(c["ref_mm"] - target) < 1e-6 for _, c in commands[-60:]) >= 60)
        held = [c for _, c in commands[-60:] if abs(c["ref_mm"] - target) < 1e-6]
        assert len(held) >= 60, f"central never held {target} mm"
        assert (fifo_dir / "central.state.json").exists()

        killed = s.pids()["central"]
        assert killed
        n_before = len(commands)
        os.kill(killed, signal.SIGKILL)
        t_kill = time.monotonic()

        # the valves' current (the sim world) sampled beside the commands
        world = WorldReader(world_path(fifo_dir))
        valves: list[tuple[float, float]] = []

        def resumed() -> bool:
            w = world.read()
            if w is not None:
                valves.append((time.monotonic(), w.inlet_mA - w.outlet_mA))
            return any(c["mode"] == "track" for t, c in commands[n_before:] if t > t_kill)

        try:
            s.pump(40, resumed)
        finally:
            world.close()
        after = [(t, c) for t, c in commands[n_before:] if t > t_kill]
        first_track = next((c for _, c in after if c["mode"] == "track"), None)
        assert first_track is not None, "the restarted central never commanded in track mode"
        assert s.pids()["central"] not in (None, killed)
        assert not pid_alive(killed)
        # the same reference: neither the head's sunk depth nor a replayed script
        assert first_track["ref_mm"] == pytest.approx(target)
        # no current jump: the first command starts from what the valves had just before it
        t_first = next(t for t, c in after if c["mode"] == "track")
        before_first = [u for t, u in valves if t < t_first]
        assert before_first, "no sim world sample before the first command"
        applied = before_first[-1]
        print(
            f"\nresumed {t_first - t_kill:.2f} s after the kill; valves {applied:.1f} mA, "
            f"first command {first_track['u_mA']:.1f} mA"
        )
        assert abs(first_track["u_mA"] - applied) <= 5.0, (
            f"first command {first_track['u_mA']:.1f} mA vs valves {applied:.1f} mA"
        )
        restarts = read_status(fifo_dir)["supervisor"]["restarts"]
        assert restarts["central"] == 1 and restarts["actuator"] == 0
    finally:
        s.stop()
        s.kill_all()
