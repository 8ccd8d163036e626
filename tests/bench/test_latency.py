"""Tests of fusion_svc/bench/latency.py's breakdown (pure) and of bench probe (a process)."""

import json
import subprocess
import sys

import pytest

from fusion_svc.bench.latency import STAGES, breakdown


def test_breakdown_follows_each_command_back_to_its_camera_frame():
    # track frames: captured 10.000, sent 10.005, central got it 10.006
    central = [
        ["track.xbox360", "tracker.xbox360", 0, 10.005, 10.000, None, 10.006],
        ["track.kinect_v2", "tracker.kinect_v2", 0, 10.012, 10.004, None, 10.013],
        ["setpoint", "op", 0, 10.0, None, None, 10.001],
    ]
    actuator = [  # the command behind the oldest frame, sent 10.030, applied 10.031
        ["command", "central", 0, 10.030, 10.000, "track", 10.031],
        ["command", "central", 1, 10.078, 10.004, "hold", 10.079],  # a hold is not counted
        ["command", "central", 2, 10.126, 9.5, "track", 10.127],  # its frame was never seen
        ["command", "central", 3, 9.0, 10.000, "track", 9.001],  # before t_from
    ]
    d = breakdown(central, actuator, t_from=10.0)
    assert d["n"] == 1 and d["unmatched_commands"] == 1
    want = dict(zip(STAGES, (5.0, 1.0, 24.0, 1.0), strict=True))
    for s, ms in want.items():
        assert d["stages"][s]["p50_ms"] == pytest.approx(ms, abs=1e-6)
    assert d["p50_ms"] == pytest.approx(31.0) and d["p99_ms"] == pytest.approx(31.0)
    # from the newest frame central had when it sent the command: kinect_v2's, captured 10.004
    assert d["newest"]["n"] == 1 and d["newest"]["p50_ms"] == pytest.approx(27.0)
    assert d["tracker"]["xbox360"]["p50_ms"] == pytest.approx(5.0)
    assert d["tracker"]["kinect_v2"]["p50_ms"] == pytest.approx(8.0)


def test_breakdown_without_commands_says_none():
    d = breakdown([], [], t_from=0.0)
    assert d["n"] == 0 and d["p50_ms"] is None and d["stages"][STAGES[0]]["p99_ms"] is None


def test_probe_runs_the_command_and_writes_its_reads_and_gc(tmp_path):
    out = tmp_path / "probe.json"
    fifo = tmp_path / "fifo"
    cmd = [sys.executable, "-m", "fusion_svc", "bench", "probe", "--out", str(out), "--"]
    cmd += ["central", "--fifo-dir", str(fifo), "--duration", "0.5"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["reads"] == [] and len(doc["gc"]["collections"]) == 3  # nobody sent anything
    assert "stopped:" in r.stderr  # central ran and stopped cleanly
