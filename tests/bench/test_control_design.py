"""``bench control-design``: the sweep's document, its page, its targets and its command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fusion_svc.bench import control_design as cd
from fusion_svc.bench.control_design_page import meets
from fusion_svc.cli import main
from fusion_svc.config import load_config
from fusion_svc.errors import EXIT_CONFIG


def _row(**cases):
    return {"cases": {f"{k}/move": v for k, v in cases.items()}}


def _m(settling, overshoot, offset, stable=True):
    return {
        "settling_s": settling,
        "overshoot_mm": overshoot,
        "ss_offset_mm": offset,
        "stable": stable,
    }


def test_meets_applies_each_cases_targets():
    ok = meets(
        _row(
            step10=_m(5.0, 0.4, 0.05),
            gain_x3=_m(None, 9.0, -0.09),  # settling and overshoot are not asked there
            patient_shift=_m(7.0, 0.0, 0.0),
            leak=_m(3.0, 0.1, 0.2),
            slow_x2=_m(3.0, 0.1, 0.0, stable=False),
        )
    )
    assert ok == {
        "step10": True,
        "gain_x3": True,
        "patient_shift": False,
        "leak": False,
        "slow_x2": False,
    }
    assert meets(_row(step10=_m(5.0, 0.6, 0.0))) == {"step10": False}


def test_a_small_sweep_writes_its_document_and_page(tmp_path):
    out, page = tmp_path / "d.json", tmp_path / "d.md"
    argv = ["bench", "control-design", "--r-u", "1", "--q-z", "0.1", "--kf-q", "0.0001"]
    argv += ["--cases", "step10", "--json", str(out), "--markdown", str(page)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["bench"] == "control-design"
    # the configured row, its three variants, then the grid's one
    assert len(doc["rows"]) == 5 and doc["rows"][0]["weights"]["configured"] is True
    assert doc["rows"][1]["weights"]["integrate"] == "estimate"
    row = doc["rows"][0]
    assert set(row["linear"]) == {f"{p}/{f}" for p in cd.ROBUST_PLANTS for f in ("quiet", "move")}
    assert set(row["cases"]) == {"step10/quiet", "step10/move"}
    assert doc["reachable"]["step10"]["reachable"] is True
    text = page.read_text()
    assert "## What the plants allow" in text and "| step10 |" in text
    # the page again from the document alone
    page2 = tmp_path / "again.md"
    argv = ["bench", "control-design", "--from-json", str(out), "--markdown", str(page2)]
    assert main(argv) == 0
    assert page2.read_text() == text


@pytest.mark.parametrize(
    ("flag", "value", "named"),
    [
        ("--integrate", "model", "--integrate"),
        ("--ff-weight", "1.5", "--ff-weight"),
        ("--r-u", "0,1", "--r-u: expected comma-separated numbers > 0"),
        ("--cases", "step10,nope", "--cases"),
        ("--limit-noise", "0.3", "--limit-noise: item '0.3' expected MM:MA"),
        ("--limit-noise", "0.3:-1", "--limit-noise: expected comma-separated numbers > 0"),
    ],
)
def test_bad_arguments_are_refused_naming_them(tmp_path, caplog, flag, value, named):
    argv = ["bench", "control-design", "--json", str(tmp_path / "x.json"), flag, value]
    assert main(argv) == EXIT_CONFIG
    assert named in caplog.text
    assert not (tmp_path / "x.json").exists()


def test_help():
    p = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "bench", "control-design", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "--ff-weight" in p.stdout and "--config" in p.stdout


def test_the_grid_rows_are_every_combination():
    cfg = load_config(None)
    grid = {"r_u_mA2": (1.0,), "q_z_mm2s2": (0.1, 0.3), "kf_q_mm2": (1e-4,)}
    doc = cd.sweep(cfg, grid, cases=())
    qs = [r["weights"].get("q_z_mm2s2") for r in doc["rows"][4:]]
    assert qs == [0.1, 0.3]


def test_confirm_runs_the_settings_through_bench_controls_closed_loop(tmp_path):
    out, page = tmp_path / "d.json", tmp_path / "d.md"
    argv = ["bench", "control-design", "--r-u", "1", "--q-z", "0.1", "--kf-q", "0.0001"]
    argv += ["--cases", "leak", "--confirm", "0.3:0.1:0.001", "--confirm-seeds", "1"]
    assert main(argv + ["--json", str(out), "--markdown", str(page)]) == 0
    conf = json.loads(out.read_text())["confirmed"]
    assert [r["weights"]["r_u_mA2"] for r in conf] == [load_config(None).central.lqi_r_u_mA2, 0.3]
    assert conf[0]["seeds"] == [2015] and set(conf[1]["cases"]) == {"leak"}
    assert len(conf[1]["cases"]["leak"]["per_seed"]["settling_s"]) == 1
    # other weights, another loop: the runs differ
    assert conf[0]["cases"]["leak"]["ss_rms_true_mm"] != conf[1]["cases"]["leak"]["ss_rms_true_mm"]
    assert "## Confirmed with the cameras' noise" in page.read_text()
    bad = ["bench", "control-design", "--json", str(tmp_path / "y.json"), "--confirm", "1:2"]
    assert main(bad) == EXIT_CONFIG
