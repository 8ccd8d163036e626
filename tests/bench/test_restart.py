"""Sanity check of fusion_svc/bench/restart.py on the real set (loose: the 0.5 s target is
judged in the benchmark, on a quiet machine)."""

import argparse
import json

from fusion_svc.bench import restart


def test_first_frame_after_a_kill():
    frames = [{"t_send": 1.0}, {"t_send": 2.0}, {"bad": 1}, {"t_send": 3.5}]
    assert restart.first_frame_after(frames, 2.0) == 3.5
    assert restart.first_frame_after(frames, 4.0) is None


def test_a_killed_tracker_comes_back_and_is_timed(tmp_path):
    p = argparse.ArgumentParser()
    restart.add_arguments(p)
    out = tmp_path / "restart.json"
    args = p.parse_args(
        ["--json", str(out), "--processes", "tracker.xbox360", "--repeats", "1", "--gap", "4"]
        + ["--warmup", "3"]
    )
    assert restart.run(args) == 0
    doc = json.loads(out.read_text())
    r = doc["processes"]["tracker.xbox360"]
    assert r["missed"] == 0 and 0 < r["median_s"] < 30.0 and r["import_s"] > 0
    assert doc["restarts"]["tracker.xbox360"] == 1 and doc["exit_code"] == 0
