"""Every fusion method on a recording: a hand-made one, built from the simulated trackers."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from fusion_svc.bench import fusion as bench
from fusion_svc.bench import scoring
from fusion_svc.bench.recorded import recorded_run, score_recording
from fusion_svc.bench.scenarios import TS, Scenario, simulate_frames, static_truth
from fusion_svc.errors import ConfigError
from fusion_svc.wire import pack_map, to_json_dict

T0 = 5000.0  # monotonic seconds of the recording's first capture


def _write(path, frames, *, world=True, garbage=False):
    with open(path, "wb") as f:
        if world:
            for k in range(int(16.0 / TS)):
                t = k * TS
                f.write(
                    pack_map(
                        {
                            "pipe": "world",
                            "t_rx": T0 + t,
                            "frame": {"t": T0 + t, "depth_mm": 700.0 + 0.3 * t, "u_cmd_mA": 0.0},
                        }
                    )
                )
        for fr in frames:
            m = to_json_dict(fr)
            m["t_send"] += T0
            m["t_capture"] += T0
            f.write(pack_map({"pipe": f"track.{fr.sensor}", "t_rx": m["t_send"], "frame": m}))
        if garbage:
            f.write(pack_map({"pipe": "track.xbox360", "t_rx": T0, "frame": {"type": "track"}}))


def _drift(t):
    return 700.0 + 0.3 * t, 0.3


def test_a_recording_scores_like_the_same_run_in_the_bench(tmp_path):
    sc = Scenario("d", _drift, duration_s=14.0)
    frames = simulate_frames(sc, seed=5)
    path = tmp_path / "run.msgpack"
    _write(path, frames, garbage=True)
    rsc, rframes, bad = recorded_run(path)
    assert bad == 1 and len(rframes) == len(frames)
    t0 = min(f.t_capture for f in frames)
    assert rframes[0].t_capture == pytest.approx(frames[0].t_capture - t0, abs=1e-6)
    # truth: the world samples, time-shifted the same way; the rate their slope
    d, v = rsc.truth(4.0)
    assert d == pytest.approx(_drift(4.0 + t0)[0], abs=1e-6) and v == pytest.approx(0.3)
    res = score_recording(path, methods=("centralized", "adaptive"))
    assert res["bad_frames_skipped"] == 1
    assert res["methods"]["centralized"]["rmse_ratio_vs_centralized"] == 1.0
    # the same frames in the bench (shifted by t0, which only moves the ticks' phase)
    direct = scoring.score_runs("adaptive", [(sc, frames)])
    assert res["methods"]["adaptive"]["rmse_mm"] == pytest.approx(direct["rmse_mm"], rel=0.15)
    # scored from 5 s on, the filters having seen every frame from the start: not a cold start
    late = score_recording(path, methods=("adaptive",), skip_s=5.0)
    warm = scoring.score_runs("adaptive", [(rsc, rframes)], score_from=5.0)
    cold = scoring.score_runs(
        "adaptive", [(rsc, [f for f in rframes if f.t_send >= 5.0])], score_from=5.0
    )
    assert late["scored_from_s"] == 5.0 and late["track_frames"] == res["track_frames"]
    assert late["methods"]["adaptive"]["rmse_mm"] == pytest.approx(warm["rmse_mm"], abs=1e-5)
    assert abs(warm["rmse_mm"] - cold["rmse_mm"]) > 1e-4


def test_a_variant_is_scored_beside_the_methods(tmp_path):
    from fusion_svc.central.fusion.adaptive import ImmParams

    sc = Scenario("s", _drift, duration_s=10.0)
    frames = simulate_frames(sc, seed=6)
    path = tmp_path / "run.msgpack"
    _write(path, frames)
    p = ImmParams(slow=(("kinect_v2", 2.0, 30.0),))
    res = score_recording(path, methods=("adaptive",), variants={"adaptive+": ("adaptive", p)})
    rsc, rframes, _ = recorded_run(path)
    assert set(res["methods"]) == {"adaptive", "adaptive+"}
    direct = scoring.score_runs("adaptive", [(rsc, rframes)], params=p)
    assert res["methods"]["adaptive+"]["rmse_mm"] == pytest.approx(direct["rmse_mm"], abs=1e-5)
    assert res["methods"]["adaptive+"]["rmse_mm"] != res["methods"]["adaptive"]["rmse_mm"]


def test_a_recording_with_no_fused_estimate_is_not_scored(tmp_path):
    from dataclasses import replace

    frames = simulate_frames(Scenario("d", _drift, duration_s=10.0), seed=7)
    _write(tmp_path / "lost.msgpack", [replace(f, state="lost") for f in frames])
    res = score_recording(tmp_path / "lost.msgpack", methods=("adaptive",))
    assert res["methods"].startswith("not scored: adaptive: a run has 0 tick(s)")


def test_a_recording_without_truth_or_frames_is_refused(tmp_path):
    frames = simulate_frames(Scenario("s", static_truth, duration_s=2.0), seed=1)
    _write(tmp_path / "a", frames, world=False)
    with pytest.raises(ConfigError, match="no 'world' records"):
        recorded_run(tmp_path / "a")
    _write(tmp_path / "b", [])
    with pytest.raises(ConfigError, match="no track frames"):
        recorded_run(tmp_path / "b")
    with pytest.raises(ConfigError, match="cannot open"):
        recorded_run(tmp_path / "absent")


def test_the_bench_command_scores_a_recording(tmp_path, monkeypatch):
    frames = simulate_frames(Scenario("d", _drift, duration_s=10.0), seed=6)
    rec = tmp_path / "run.msgpack"
    _write(rec, frames)
    monkeypatch.setattr(
        bench, "run_bench", lambda seed, mc_runs, disagreement_runs: {"scenarios": {}}
    )
    out = tmp_path / "b.json"
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    absent = str(tmp_path / "absent")
    args = p.parse_args(
        [
            "--json",
            str(out),
            "--seed",
            "1",
            "--mc-runs",
            "1",
            "--bias-runs",
            "1",
            "--tracks",
            absent,
            "--ident",
            absent,
            "--static",
            absent,
            "--recording",
            str(rec),
        ]
    )
    assert bench.run(args) == 0
    doc = json.loads(out.read_text())
    (row,) = doc["recorded"]
    assert set(row) == {"all", "from_30_s"}
    assert np.isfinite(row["all"]["methods"]["adaptive"]["nees_mean"])
    assert row["from_30_s"]["methods"] == "not scored: 10.0 s recorded, less than 35 s"
    monkeypatch.setattr(bench, "run_bench", None)  # refused before the bench runs
    args.recording = [tmp_path / "missing.msgpack"]
    with pytest.raises(ConfigError, match="cannot open"):
        bench.run(args)
    _write(tmp_path / "real.msgpack", frames, world=False)  # a real testbed's: no truth
    args.recording = [tmp_path / "real.msgpack"]
    with pytest.raises(ConfigError, match="no 'world' records"):
        bench.run(args)


def test_the_tick_bench_times_central_on_a_recording(tmp_path):
    """``bench tick``: every tick of the recording timed, per method, through central's core."""
    from fusion_svc.bench import tick

    frames = simulate_frames(Scenario("d", _drift, duration_s=6.0), seed=8)
    rec = tmp_path / "run.msgpack"
    _write(rec, frames)
    out = tmp_path / "tick.json"
    p = argparse.ArgumentParser()
    tick.add_arguments(p)
    assert (
        tick.run(
            p.parse_args(
                [
                    "--recording",
                    str(rec),
                    "--json",
                    str(out),
                    "--methods",
                    "naive,adaptive",
                    "--repeats",
                    "2",
                ]
            )
        )
        == 0
    )
    doc = json.loads(out.read_text())
    ticks = 2 * int(np.ceil(doc["duration_s"] / doc["ts_s"]))
    for m in ("naive", "adaptive"):
        r = doc["methods"][m]
        assert abs(r["ticks"] - ticks) <= 2
        assert 0 < r["us_median"] <= r["us_p90"] <= r["us_p99"] <= r["us_max"]
    with pytest.raises(ConfigError, match="--repeats"):
        tick.run(p.parse_args(["--recording", str(rec), "--json", str(out), "--repeats", "0"]))
