"""`fusion-svc bench control`: the metrics, the replay scripts, the JSON shape."""

from __future__ import annotations

import argparse
import json

import pytest

from fusion_svc.bench import control
from fusion_svc.bench.control_scoring import METRICS
from fusion_svc.config import load_config
from fusion_svc.errors import ConfigError

CFG = load_config(None)
METRICS = set(METRICS)


def test_replay_cases_are_offsets_from_the_first_fused_depth(tmp_path):
    (tmp_path / "expt1_run0_setpoint_mm.csv").write_text("700.000\n" * 5 + "702.500\n" * 7)
    (tmp_path / "expt1_run0_fused_mm.csv").write_text("694.000\n690.0\n")
    (tmp_path / "expt1_run2_fused_mm.csv").write_text("693.0\n")  # no setpoint file: left out
    runs = control.replay_cases(tmp_path)
    assert list(runs) == ["expt1_run0"]
    script, duration, first = runs["expt1_run0"]
    assert script == "0.0000:6,0.8333:8.5" and duration == pytest.approx(2.0)
    assert first == pytest.approx(6.0)
    assert control.replay_cases(tmp_path / "absent") is None


def _tiny(**kw):
    cases = (
        control.Case("step10", "nominal", ref_script="2:-10", duration_s=5.0, move_at_s=2.0),
        control.Case(
            "patient_shift", "nominal", ref_script="", duration_s=5.0, move_at_s=2.0, shift_mm=3.0
        ),
    )
    return control.run_bench(
        CFG, controllers=("paper-lqg",), seeds=1, quiet_minutes=0.05, cases=cases, **kw
    )


def test_json_shape_of_a_tiny_run(tmp_path):
    (tmp_path / "expt2_run1_setpoint_mm.csv").write_text("691.0\n" * 18)
    (tmp_path / "expt2_run1_fused_mm.csv").write_text("690.0\n")
    # 25 mm lower: within the nominal plant's travel, beyond gain_x0.3's zero-flow depth
    (tmp_path / "expt1_run1_setpoint_mm.csv").write_text("715.0\n" * 18)
    (tmp_path / "expt1_run1_fused_mm.csv").write_text("690.0\n")
    doc = json.loads(json.dumps(_tiny(replay=tmp_path)))  # plain JSON all through
    assert set(doc) == {"cases", "default", "settings"}
    assert doc["default"] == CFG.central.controller
    assert set(doc["cases"]) == {
        "step10",
        "patient_shift",
        "testbed_replay",
        "testbed_replay_gain_x0.3",
        "quiet",
    }
    step = doc["cases"]["step10"]["paper-lqg"]
    assert set(step) == METRICS | {"per_seed"} and set(step["per_seed"]) == METRICS
    assert len(step["per_seed"]["settling_s"]) == 1
    shift = doc["cases"]["patient_shift"]["paper-lqg"]
    assert "hold_latency_ms" in shift and len(shift["per_seed"]["hold_latency_ms"]) == 1
    replay = doc["cases"]["testbed_replay"]["paper-lqg"]
    assert METRICS <= set(replay) and set(replay["runs"]) == {"expt1_run1", "expt2_run1"}
    runs = doc["settings"]["replay"]["runs"]
    assert runs["expt2_run1"]["offset_mm"] == pytest.approx(1.0)
    # a set-point the plant cannot hold is left out of the medians, and named
    assert not runs["expt1_run1"]["reachable"]["gain_x0.3"]["reachable"]
    assert runs["expt1_run1"]["reachable"]["nominal"]["reachable"]
    assert replay["unreachable"] == []
    weak = doc["cases"]["testbed_replay_gain_x0.3"]["paper-lqg"]
    assert weak["unreachable"] == ["expt1_run1"]
    assert weak["ss_offset_mm"] == weak["runs"]["expt2_run1"]["ss_offset_mm"][0]
    assert weak["runs"]["expt1_run1"]["ss_offset_mm"][0] != weak["ss_offset_mm"]
    from fusion_svc.bench.results import control_markdown

    page = control_markdown(doc, source="c.json")
    section = page.split("## testbed_replay_gain_x0.3")[1].split("## ")[0]
    assert "left out" in section and "expt1_run1" in section
    assert "left out" not in page.split("## testbed_replay\n")[1].split("## ")[0]
    quiet = doc["cases"]["quiet"]["paper-lqg"]
    assert quiet["minutes"] == 0.05 and quiet["false_holds_per_hour"] >= 0.0
    s = doc["settings"]
    assert s["seeds"] == [2015] and s["tolerance_mm"] == CFG.central.tolerance_mm
    assert set(s["plants"]) == {"nominal", "gain_x0.3"} and s["plants"]["nominal"]["leak_mA"] == 0
    # what the plant allows where each case ends: the raise's set-point, the shift's -3 mm
    reach = {n: s["cases"][n]["reachable"] for n in ("step10", "patient_shift")}
    assert reach["step10"]["target_mm"] == pytest.approx(690.0) and reach["step10"]["reachable"]
    assert reach["patient_shift"]["target_mm"] == pytest.approx(697.0)


def test_testbed_replay_is_skipped_when_the_data_is_absent(tmp_path):
    doc = _tiny(replay=tmp_path / "absent")
    for name in ("testbed_replay", "testbed_replay_gain_x0.3"):
        assert doc["cases"][name].startswith("skipped: ") and "not found" in doc["cases"][name]
    assert "replay" not in doc["settings"]
    empty = _tiny(replay=tmp_path)  # the folder, but no run in it
    assert empty["cases"]["testbed_replay"].startswith("skipped: no run in ")


def _parse(*argv):
    p = argparse.ArgumentParser()
    control.add_arguments(p)
    return p.parse_args(argv)


def test_cli_defaults_and_refusals(tmp_path):
    args = _parse("--json", str(tmp_path / "o.json"))
    assert args.controllers == "paper-lqg,lqi" and args.seeds == 4 and args.quiet_minutes == 30
    with pytest.raises(SystemExit):
        _parse("--json", "o.json", "--seeds", "0")
    with pytest.raises(ConfigError, match="controller"):
        control.run(_parse("--json", str(tmp_path / "o.json"), "--controllers", "paper-lqg,pid"))
    with pytest.raises(ConfigError, match="--quiet-minutes"):
        control.run(_parse("--json", str(tmp_path / "o.json"), "--quiet-minutes", "-1"))
    assert not (tmp_path / "o.json").exists()


def test_cli_writes_the_json(tmp_path, monkeypatch):
    monkeypatch.setattr(
        control,
        "CASES",
        (control.Case("step10", "nominal", "1:-5", duration_s=3.0, move_at_s=1.0),),
    )
    out = tmp_path / "o.json"
    args = _parse(
        "--json",
        str(out),
        "--controllers",
        "paper-lqg",
        "--seeds",
        "1",
        "--quiet-minutes",
        "0",
        "--replay",
        str(tmp_path / "absent"),
    )
    assert control.run(args) == 0
    doc = json.loads(out.read_text())
    assert list(doc["cases"]) == ["step10", "testbed_replay", "testbed_replay_gain_x0.3"]
    assert doc["settings"]["wall_s"] >= 0  # rounded to 0.1 s: a fast run may read 0.0
    page = tmp_path / "control.md"  # the results page, again from the JSON alone
    assert control.run(_parse("--from-json", str(out), "--markdown", str(page))) == 0
    text = page.read_text()
    assert "## step10" in text and "| paper-lqg | " in text
    with pytest.raises(ConfigError, match="expected --json"):
        control.run(_parse("--seeds", "1"))


def test_testbed_cases_run_the_default_controller_with_the_profiles_sign_check():
    cases = {c.name: c for c in control.CASES}
    fitted, matched = cases["testbed_fitted"], cases["testbed_fitted_matched"]
    assert fitted.plant == matched.plant == "testbed_fitted"
    assert not fitted.matched and matched.matched
    short = control.Case("testbed_fitted", "testbed_fitted", "", duration_s=3.0, move_at_s=1.0)
    (run,) = control.case_runs(CFG, short, "lqi", [2015])
    assert set(run) == METRICS


def test_merge_cases_replaces_only_the_cases_rerun():
    base = {
        "cases": {"step10": {"lqi": {"a": 1}}, "testbed_fitted": {"lqi": {"a": 0}}},
        "settings": {"seeds": [1, 2, 3, 4], "cases": {"step10": {}}, "plants": {"nominal": {}}},
    }
    part = {
        "cases": {"testbed_fitted": {"lqi": {"a": 2}}},
        "settings": {
            "seeds": [7],
            "controllers": ["lqi"],
            "wall_s": 3.0,
            "cases": {"testbed_fitted": {"plant": "testbed_fitted"}},
            "plants": {"testbed_fitted": {"rest_mm": 690.0}},
        },
    }
    out = control.merge_cases(base, part)
    assert out["cases"]["step10"] == {"lqi": {"a": 1}}
    assert out["cases"]["testbed_fitted"] == {"lqi": {"a": 2}}
    assert out["settings"]["seeds"] == [1, 2, 3, 4]
    assert out["settings"]["plants"]["testbed_fitted"] == {"rest_mm": 690.0}
    assert out["settings"]["partial_runs"] == [
        {"cases": ["testbed_fitted"], "seeds": [7], "controllers": ["lqi"], "wall_s": 3.0}
    ]
    assert base["cases"]["testbed_fitted"] == {"lqi": {"a": 0}}  # not modified


def test_cases_flag_is_checked(tmp_path):
    with pytest.raises(ConfigError, match=r"--cases: expected some of .*found \['nope'\]"):
        control.run(_parse("--json", str(tmp_path / "o.json"), "--cases", "nope"))
    with pytest.raises(ConfigError, match="--update: expected --cases"):
        control.run(_parse("--json", str(tmp_path / "o.json"), "--update", str(tmp_path / "x")))
