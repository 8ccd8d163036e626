"""`fusion-svc bench fusion`: simulated trackers, metrics, JSON shape, real-data replay."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.bench import fusion as bench
from fusion_svc.bench import scenarios, scoring
from fusion_svc.central.fusion import METHODS
from fusion_svc.errors import ConfigError

SHORT = scenarios.Scenario("short", scenarios._drift, duration_s=6.0)
TRACKS = bench.DEFAULT_TRACKS


def test_score_method_metrics():
    frames = scenarios.simulate_frames(SHORT, seed=3)
    r = scoring.score_method("bar-shalom-campo", SHORT, frames)
    assert set(r) == {
        "rmse_mm",
        "nees_mean",
        "nees_in_bounds",
        "nees_below",
        "nees_above",
        "fused_std_mm",
        "max_step_mm",
    }
    assert 0.2 < r["rmse_mm"] < 3.0 and 0.0 <= r["nees_in_bounds"] <= 1.0
    assert r["nees_in_bounds"] + r["nees_below"] + r["nees_above"] == pytest.approx(1.0)


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    return p.parse_args(argv)


def test_bench_json_shape(tmp_path, monkeypatch):
    quick = bench.run_bench
    monkeypatch.setattr(
        bench,
        "run_bench",
        lambda seed, mc_runs, disagreement_runs: quick(
            seed=seed,
            scenarios=(SHORT,),
            matched=False,
            disagreement_runs=disagreement_runs,
            quiet_s=10.0,
            quiet_runs=1,
            mc_runs=mc_runs,
        ),
    )
    out = tmp_path / "fusion.json"
    absent = str(tmp_path / "absent")
    page = tmp_path / "results" / "fusion.md"
    assert (
        bench.run(
            _parse(
                "--json",
                str(out),
                "--seed",
                "7",
                "--tracks",
                absent,
                "--mc-runs",
                "2",
                "--bias-runs",
                "1",
                "--ident",
                absent,
                "--static",
                absent,
                "--markdown",
                str(page),
            )
        )
        == 0
    )
    doc = json.loads(out.read_text())
    text = page.read_text()  # the results page, generated from the same document
    assert "### short" in text and f"| {doc['default']} | " in text
    assert f"{doc['scenarios']['short']['adaptive']['rmse_mm']:.4g}" in text
    again = tmp_path / "again.md"  # and again from the JSON alone, without running anything
    monkeypatch.setattr(bench, "run_bench", None)
    assert bench.run(_parse("--from-json", str(out), "--markdown", str(again))) == 0
    assert again.read_text() == text
    with pytest.raises(ConfigError, match="expected --markdown"):
        bench.run(_parse("--from-json", str(out)))
    with pytest.raises(ConfigError, match="expected --json"):
        bench.run(_parse("--seed", "7"))
    assert doc["default"] in METHODS and doc["settings"]["mc_runs"] == 2
    row = doc["scenarios"]["short"]
    assert set(row) == set(METHODS)
    for v in row.values():
        assert {"rmse_mm", "nees_mean", "nees_in_bounds", "rmse_ratio_vs_centralized"} <= set(v)
    assert row["centralized"]["rmse_ratio_vs_centralized"] == 1.0
    assert doc["real_data"].startswith("skipped")
    assert doc["command_model"].startswith("skipped")
    assert doc["recorded_noise"].startswith("skipped")
    dis = doc["disagreement"]
    assert set(dis["tests"]) == {"cusum+cross", "cusum", "chi2-tracks"}
    for row in dis["tests"].values():
        for s in ("xbox360", "kinect_v2"):
            assert {"delay_median_s", "delay_p90_s", "within_0_5_s"} <= set(row[s])
        assert "false_episodes_per_min" in row and "false_episodes_in_motion_runs" in row
    assert {"cusum", "window"} <= set(dis["oracle"]["xbox360"])
    for s in ("xbox360", "kinect_v2"):  # one bias run per camera: scored, or held at onset
        out = dis["bias_outcome"][s]
        assert sum(out["ended_with"].values()) + out["up_at_onset"] == 1


def test_monte_carlo_pools_the_runs():
    runs = [(SHORT, scenarios.simulate_frames(SHORT, seed=s)) for s in (3, 4)]
    one = [scoring.score_method("adaptive", sc, fr) for sc, fr in runs]
    both = scoring.score_runs("adaptive", runs)
    assert both["rmse_mm"] == pytest.approx(
        np.sqrt(np.mean([r["rmse_mm"] ** 2 for r in one])), rel=0.02
    )
    assert (
        min(r["nees_in_bounds"] for r in one)
        <= both["nees_in_bounds"]
        <= max(r["nees_in_bounds"] for r in one)
    )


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


@pytest.mark.parametrize("q", [0.02, 30.0], ids=["quiet", "fast"])
def test_a_static_head_makes_any_steady_filter_cautious(q):
    r = bench.static_truth_nees(q)
    assert r["actual_dd"] < r["P_dd"] and r["actual_vv"] < 0.5 * r["P_vv"]
    assert r["nees_mean"] == pytest.approx(1.0, abs=0.05)  # not 2, whatever q
    assert 0.90 < r["nees_in_bounds"] < 0.95 and r["nees_below"] > 0.05


def test_mc_runs_must_be_a_positive_whole_number(capsys):
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert p.parse_args(["--json", "x", "--mc-runs", "3"]).mc_runs == 3
    for bad in ("0", "two"):
        with pytest.raises(SystemExit):
            p.parse_args(["--json", "x", "--mc-runs", bad])
        assert f"expected a whole number >= 1, found {bad!r}" in capsys.readouterr().err


def test_bias_runs_are_bounded_by_the_seed_layout(capsys):
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert p.parse_args(["--json", "x"]).bias_runs == 20
    assert p.parse_args(["--json", "x", "--bias-runs", "100"]).bias_runs == 100
    with pytest.raises(SystemExit):
        p.parse_args(["--json", "x", "--bias-runs", "501"])
    assert "expected at most 500 runs per camera, found 501" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        p.parse_args(["--json", "x", "--bias-runs", "0"])
    assert "expected a whole number >= 1, found '0'" in capsys.readouterr().err


def test_the_published_model_does_not_predict_the_real_heads_motion():
    ident = TRACKS.parents[1] / "ident"
    if not ident.is_dir():
        pytest.skip(f"real data not present at {ident}")
    res = bench.command_model_check(ident)
    assert set(res["runs"]) == {"fgwn", "sawtooth", "sawtooth_val"}
    corr = {name: [r["correlation"] for r in rows] for name, rows in res["runs"].items()}
    ratio = {
        name: [r["std_ratio_model_vs_measured"] for r in rows] for name, rows in res["runs"].items()
    }
    assert max(corr["fgwn"]) < 0.0 and min(ratio["fgwn"]) > 3.0  # the wrong way, 3× too big
    assert max(map(abs, corr["sawtooth_val"])) < 0.1  # nothing
    assert max(corr["sawtooth"]) < 0.6 and max(ratio["sawtooth"]) < 0.6
