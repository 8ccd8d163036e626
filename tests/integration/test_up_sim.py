"""The whole set under `fusion-svc up --sim`: kill -9 one tracker, the rest carries on.

Real processes, real pipes, in a temp pipe directory; ~25 s.
"""

import json
import os
import select
import signal
import time

import numpy as np
import pytest

from fusion_svc.status import read_status
from tests.conftest import pid_alive
from tests.faults.simset import SimSet

pytestmark = pytest.mark.slow


def test_kill_9_tracker_restarts_alone_loop_keeps_commanding(fifo_dir, tmp_path):
    s = SimSet(fifo_dir, tmp_path / "logs", duration_s=40, taps=("command", "track.kinect_v2"))
    try:
        cmd_tap, v2_tap = s.taps["command"], s.taps["track.kinect_v2"]
        commands, v2_lines = [], []
        killed = back_after = None
        before = {}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 24:
            select.select([cmd_tap, v2_tap], [], [], 0.05)
            now = time.monotonic()
            commands += [(now, c) for c in cmd_tap.read()]
            v2_lines += v2_tap.read()
            if killed is None and len(commands) > 100 and len(v2_lines) > 60:
                before = s.pids()
                killed = before["tracker.xbox360"]
                t_kill = now
                os.kill(killed, signal.SIGKILL)
            if killed is not None and back_after is None:
                pid = s.pids().get("tracker.xbox360")
                st = read_status(fifo_dir).get("tracker.xbox360", {})
                if pid not in (None, killed) and st.get("pid") == pid:
                    back_after = now - t_kill
            if back_after is not None and now - t_kill > back_after + 4:
                break
        assert killed is not None, "the set never got going (no commands / no v2 frames)"
        gap_ms = float(np.diff([c["t_send"] for _, c in commands]).max()) * 1000
        print(f"\nkill -9 -> back after {back_after} s; largest command gap {gap_ms:.0f} ms")
        assert back_after is not None and back_after < 2.0, (
            f"tracker.xbox360 not back within 2 s (after {back_after})"
        )
        after = s.pids()
        for name in ("actuator", "central", "tracker.kinect_v2"):
            assert after[name] == before[name], f"{name} was restarted too"
        assert not pid_alive(killed)
        sup = read_status(fifo_dir)["supervisor"]["restarts"]
        assert sup == {"actuator": 0, "central": 0, "tracker.xbox360": 1, "tracker.kinect_v2": 0}
        # central kept commanding: no gap longer than 3 control periods (by its own send stamps)
        t_send = np.array([c["t_send"] for _, c in commands])
        gaps = np.diff(t_send)
        assert gaps.max() <= 3 * 0.048, f"command gap {gaps.max() * 1000:.0f} ms"
        # through the kill, central kept fusing the other camera: mode stayed 'track'
        modes = {c["mode"] for _, c in commands[50:]}
        assert modes == {"track"}, modes
        # the tap reader saw JSON frames; central saw no seq gap on the real pipe
        assert all(m["type"] == "track" and m["sensor"] == "kinect_v2" for m in v2_lines)
        central = json.loads((fifo_dir / "status" / "central.json").read_text())
        assert central["seq_gaps"]["track.kinect_v2"] == 0
    finally:
        code = s.stop()
        s.kill_all()
    assert code == 0
    st = read_status(fifo_dir)["supervisor"]["children"]
    assert all(c["pid"] is None for c in st.values())
    for pid in after.values():
        assert not pid_alive(pid)
