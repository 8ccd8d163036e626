import json

import numpy as np
import pytest

from fusion_svc.cli import main
from fusion_svc.errors import EXIT_CONFIG, ConfigError
from fusion_svc.sysid.data import read_column


def test_read_column_names_file_and_line(tmp_path):
    p = tmp_path / "u.csv"
    p.write_text("1.0\n\n2.5\nabc\n")
    with pytest.raises(
        ConfigError,
        match=r"input file .*u\.csv, line 4: expected one number, "
        r"found 'abc'",
    ):
        read_column(p, what="input")
    p.write_text("1.0\nnan\n")
    with pytest.raises(ConfigError, match="line 2: expected a finite number"):
        read_column(p)
    with pytest.raises(ConfigError, match="missing.csv: not found"):
        read_column(tmp_path / "missing.csv")
    (tmp_path / "e.csv").write_text("\n\n")
    with pytest.raises(ConfigError, match="no numbers in it"):
        read_column(tmp_path / "e.csv")


def test_blank_lines_are_skipped(tmp_path):
    p = tmp_path / "y.csv"
    p.write_text("1\n\n2\n3\n")
    np.testing.assert_array_equal(read_column(p), [1, 2, 3])


def test_fit_with_a_bad_file_exits_78(tmp_path, caplog):
    (tmp_path / "u.csv").write_text("1\n2\nx\n")
    (tmp_path / "y.csv").write_text("1\n2\n3\n")
    code = main(
        [
            "sysid",
            "fit",
            "--input",
            str(tmp_path / "u.csv"),
            "--output",
            str(tmp_path / "y.csv"),
            "--ts",
            "0.048",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == EXIT_CONFIG
    assert "line 3" in caplog.text


def test_design_run_fit_end_to_end(tmp_path, capsys):
    sig = tmp_path / "sig.csv"
    assert (
        main(
            [
                "sysid",
                "design",
                "--kind",
                "prbs",
                "--n",
                "1500",
                "--register",
                "6",
                "--hold",
                "25",
                "--mean",
                "120",
                "--amplitude",
                "25",
                "--out",
                str(sig),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "crest factor 1.0" in out and (tmp_path / "sig_spectrum.png").stat().st_size > 0
    exp = tmp_path / "exp"
    assert (
        main(
            [
                "sysid",
                "run",
                "--signal",
                str(sig),
                "--ts",
                "0.048",
                "--plant-only",
                "--out",
                str(exp),
            ]
        )
        == 0
    )
    fit = tmp_path / "fit"
    assert (
        main(
            [
                "sysid",
                "fit",
                "--input",
                str(exp / "input.csv"),
                "--output",
                str(exp / "output.csv"),
                "--ts",
                "0.048",
                "--orders",
                "2",
                "3",
                "--structure",
                "ss",
                "armax",
                "arx",
                "--no-plots",
                "--out",
                str(fit),
            ]
        )
        == 0
    )
    doc = json.loads((fit / "fit.json").read_text())
    assert doc["ts"] == 0.048 and doc["split"] == 0.6
    assert {(m["structure"], m["order"]) for m in doc["models"]} == {
        (s, n) for s in ("ss", "armax", "arx") for n in (2, 3)
    }
    for m in doc["models"]:
        for part in ("train", "test"):
            assert set(m[part]) == {"mse", "fit_1step", "fit_sim", "fpe"}
    assert doc["chosen"]["structure"] in ("ss", "armax", "arx") and doc["hankel_sv"]
    assert "| ss | 2 |" in (fit / "table.md").read_text()
    from fusion_svc.model import load_model

    assert load_model(fit / "model.toml").order == doc["chosen"]["order"]


def test_run_plant_only_refuses_another_period(tmp_path, caplog):
    (tmp_path / "s.csv").write_text("100\n100\n")
    code = main(
        [
            "sysid",
            "run",
            "--signal",
            str(tmp_path / "s.csv"),
            "--ts",
            "0.05",
            "--plant-only",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == EXIT_CONFIG
    assert "own period 0.048" in caplog.text


def test_run_refuses_a_signal_that_drives_the_head_to_a_stop(tmp_path, caplog):
    """Checked on the sim plant before anything starts: 65 ↔ 190 mA steps held 14 s overshoot
    the closest stop (the steady depth at 190 mA is 0.2 mm inside it)."""
    sig = tmp_path / "s.csv"
    assert (
        main(
            [
                "sysid",
                "design",
                "--kind",
                "prbs",
                "--n",
                "3000",
                "--register",
                "4",
                "--hold",
                "300",
                "--mean",
                "127.5",
                "--amplitude",
                "62.5",
                "--out",
                str(sig),
            ]
        )
        == 0
    )
    code = main(
        ["sysid", "run", "--signal", str(sig), "--ts", "0.048", "--out", str(tmp_path / "o")]
    )
    assert code == EXIT_CONFIG
    assert "at a travel stop" in caplog.text and "--allow-travel-limit" in caplog.text
    assert not (tmp_path / "o").exists()
