"""`fusion-svc bench fusion`: simulated trackers, metrics, JSON shape, real-data replay."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.bench import fusion as bench
from fusion_svc.central.fusion import METHODS

SHORT = bench.Scenario("short", bench._drift, duration_s=6.0)
TRACKS = bench.DEFAULT_TRACKS


def test_frames_arrive_out_of_capture_order_across_cameras():
    frames = bench.simulate_frames(bench.Scenario("s", bench._static, duration_s=3.0), seed=1)
    assert [f.t_send for f in frames] == sorted(f.t_send for f in frames)
    for s in ("xbox360", "kinect_v2"):
        own = [f.t_capture for f in frames if f.sensor == s]
        assert own == sorted(own) and 80 <= len(own) <= 100  # 30 Hz with jitter
    assert any(a.t_capture > b.t_capture for a, b in zip(frames, frames[1:]))
    assert frames[-1].K is not None and frames[-1].z is not None


def test_dropout_restarts_the_tracker():
    sc = bench.Scenario("d", bench._static, duration_s=8.0, dropout=("kinect_v2", 3.0, 5.0))
    v2 = [f for f in bench.simulate_frames(sc, seed=2) if f.sensor == "kinect_v2"]
    assert not any(3.0 <= f.t_capture < 5.0 for f in v2)
    first_after = next(f for f in v2 if f.t_capture >= 5.0)
    assert first_after.seq == 0 and first_after.K is None


def test_score_method_metrics():
    frames = bench.simulate_frames(SHORT, seed=3)
    r = bench.score_method("bar-shalom-campo", SHORT, frames)
    assert set(r) == {"rmse_mm", "nees_mean", "nees_in_bounds", "fused_std_mm", "max_step_mm"}
    assert 0.2 < r["rmse_mm"] < 3.0 and 0.0 <= r["nees_in_bounds"] <= 1.0


def test_bench_json_shape(tmp_path, monkeypatch):
    quick = bench.run_bench
    monkeypatch.setattr(bench, "run_bench", lambda seed: quick(
        seed=seed, scenarios=(SHORT,), matched=False, disagreement_runs=1, quiet_s=10.0))
    out = tmp_path / "fusion.json"
    args = argparse.Namespace(json=str(out), seed=7, tracks=tmp_path / "absent")
    assert bench.run(args) == 0
    doc = json.loads(out.read_text())
    assert doc["default"] in METHODS
    row = doc["scenarios"]["short"]
    assert set(row) == set(METHODS)
    for m, v in row.items():
        assert {"rmse_mm", "nees_mean", "nees_in_bounds", "rmse_ratio_vs_centralized"} <= set(v)
    assert row["centralized"]["rmse_ratio_vs_centralized"] == 1.0
    assert doc["real_data"].startswith("skipped")
    assert {"delay_median_s", "within_0_5_s", "false_episodes_per_min"} <= set(
        doc["disagreement"])


def test_real_tracks_replay():
    if not TRACKS.is_dir():
        pytest.skip(f"real data not present at {TRACKS}")
    res = bench.replay_real_tracks(Path(TRACKS))
    assert set(res["runs"]) == {"runA", "runB", "runC"}
    v = res["local_var_mm2"]
    for row in res["runs"].values():
        naive = row["naive"]["fused_var_mm2"]
        bsc = row["bar-shalom-campo"]["fused_var_mm2"]
        assert naive < bsc < min(v.values())  # correlation makes fusion gain less
        assert np.isfinite(row["bar-shalom-campo"]["rms_diff_vs_logged_fused_mm"])
        assert 0.0 < row["logged_fused_weight_on_v2"] < 1.0
