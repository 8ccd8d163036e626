"""``sysid fit`` with several runs: pairs or a closed-loop folder, the files it writes."""

from __future__ import annotations

import json

import numpy as np
from scipy.signal import lfilter

from fusion_svc.cli import main
from fusion_svc.errors import EXIT_CONFIG
from fusion_svc.model import load_model


def _write_runs(d, n_runs=3, n=400):
    """Open-loop runs of y = o_r + 0.02 q⁻¹/(1 − 0.8 q⁻¹) u (DC gain +0.1 mm/mA)."""
    d.mkdir()
    for i in range(n_runs):
        rng = np.random.default_rng(i)
        u = np.repeat(rng.uniform(60, 160, n // 20), 20)
        pre = np.full(200, u[0])  # from rest at the first current
        y = 680.0 + i + lfilter([0.0, 0.02], [1.0, -0.8], np.r_[pre, u])[200:]
        y = y + 0.02 * rng.standard_normal(n)
        np.savetxt(d / f"expt1_run{i}_current_mA.csv", np.r_[170.0, u], fmt="%.4f")
        np.savetxt(d / f"expt1_run{i}_fused_mm.csv", np.r_[y[0], y], fmt="%.4f")
        np.savetxt(d / f"expt1_run{i}_setpoint_mm.csv", np.full(n + 1, 690.0), fmt="%.3f")


def test_fit_runs_folder_writes_table_json_and_model(tmp_path, capsys):
    _write_runs(tmp_path / "cl")
    out = tmp_path / "fit"
    args = ["sysid", "fit", "--runs", str(tmp_path / "cl"), "--orders", "1", "2"]
    args += ["--structure", "arx", "oe", "--hammerstein-order", "0", "--out", str(out)]
    assert main(args) == 0
    doc = json.loads((out / "fit.json").read_text())
    assert [(r["structure"], r["order"]) for r in doc["rows"]] == [
        ("arx", 1),
        ("arx", 2),
        ("oe", 1),
        ("oe", 2),
    ]
    chosen = doc["rows"][doc["chosen"]]
    assert chosen["fit_sim_median"] > 90.0
    assert abs(chosen["model"]["dc_gain_mm_per_mA"] - 0.1) < 0.01
    assert doc["sign_evidence"]["positive_start_gain_runs"] >= 0
    m = load_model(out / "model.toml")
    assert m.ts == 0.048
    assert abs(1000 * m.dc_gain_m_per_mA - 0.1) < 0.01  # resampling keeps the DC gain
    text = capsys.readouterr()
    assert "(chosen)" in (out / "table.md").read_text() and "leave-one-out" in text.err


def test_fit_pairs_and_bad_input(tmp_path, caplog):
    _write_runs(tmp_path / "cl", n_runs=2)
    cl = tmp_path / "cl"
    ins = [str(cl / f"expt1_run{i}_current_mA.csv") for i in range(2)]
    outs = [str(cl / f"expt1_run{i}_fused_mm.csv") for i in range(2)]
    base = ["sysid", "fit", "--ts", "0.1667", "--orders", "1", "--structure", "arx"]
    base += ["--hammerstein-order", "0"]
    assert main(base + ["--input", *ins, "--output", *outs, "--out", str(tmp_path / "f")]) == 0
    assert main(base + ["--input", *ins, "--output", outs[0], "--out", str(tmp_path / "g")]) == (
        EXIT_CONFIG
    )
    assert "expected as many inputs as outputs, found 2 and 1" in caplog.text
    assert main(["sysid", "fit", "--runs", str(tmp_path / "none"), "--out", str(tmp_path)]) == (
        EXIT_CONFIG
    )
    assert "expected a folder of closed-loop runs" in caplog.text
    bad = base + ["--runs", str(cl), "--structure", "ss", "--out", str(tmp_path / "h")]
    assert main(bad) == EXIT_CONFIG
    assert "several runs take some of arx, armax, oe, found ['ss']" in caplog.text


def test_fit_runs_writes_summary_limits_and_doc_section(tmp_path, caplog):
    from fusion_svc.sysid.multi_cli import DOC_BEGIN, DOC_END

    _write_runs(tmp_path / "cl")
    page = tmp_path / "page.md"
    page.write_text(f"# Page\n\nprose\n\n{DOC_BEGIN}\nstale\n{DOC_END}\n\nmore prose\n")
    out = tmp_path / "fit"
    args = ["sysid", "fit", "--runs", str(tmp_path / "cl"), "--orders", "1"]
    args += ["--structure", "oe", "--hammerstein-order", "0", "--out", str(out)]
    assert main(args + ["--doc", str(page)]) == 0
    doc = json.loads((out / "fit.json").read_text())
    row = doc["rows"][0]
    # open-loop runs with offsets 680, 681, 682: the training runs' mean is 1 mm off at most
    assert row["fit_sim_train_median"] < row["fit_sim_median"]
    assert set(doc["limits"]["per_run"]) == {f"expt1_run{i}" for i in range(3)}
    assert doc["limits"]["camera"] is None  # no sensor_logs/static beside the folder
    text = page.read_text()
    summary = (out / "summary.md").read_text()
    assert text.startswith("# Page\n\nprose\n") and text.endswith("more prose\n")
    assert summary in text and "stale" not in text and "**median**" in summary
    assert main(args + ["--noise-logs", str(tmp_path)]) == EXIT_CONFIG
    assert "--noise-logs" in caplog.text and "xbox_raw_face_depth_mm.csv" in caplog.text
    page.write_text("# no markers\n")
    assert main(args + ["--doc", str(page)]) == EXIT_CONFIG
    assert "expected one line" in caplog.text
