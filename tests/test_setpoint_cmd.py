"""`fusion-svc setpoint`: local validation, one frame on the pipe, a clear error without central."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time

import pytest

from fusion_svc.cli import main
from fusion_svc.errors import EXIT_CONFIG, EXIT_FAILURE, ConfigError
from fusion_svc.pipes import FifoReader
from fusion_svc.setpoint_cmd import frame_from_args
from fusion_svc.wire import SetpointFrame


def test_no_central_running_fails_naming_the_pipe(tmp_path):
    """Nothing at --fifo-dir: exit 1 at once, naming the pipe; the directory is not created."""
    fifo = tmp_path / "fifo"
    t0 = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "setpoint", "695", "--fifo-dir", str(fifo)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == EXIT_FAILURE, out.stderr
    assert f"{fifo / 'setpoint'}: no such pipe: central is not running" in out.stderr
    assert not fifo.exists() and time.monotonic() - t0 < 30


def test_a_pipe_without_a_reader_fails_without_blocking(tmp_path, caplog):
    """The pipe left behind by a central that stopped: no reader, exit 1, never a wait."""
    os.mkfifo(tmp_path / "setpoint", 0o600)
    t0 = time.monotonic()
    assert main(["setpoint", "--by", "-5", "--fifo-dir", str(tmp_path)]) == EXIT_FAILURE
    assert time.monotonic() - t0 < 2.0
    assert "setpoint: no reader: central is not running; not sent" in caplog.text


@pytest.mark.parametrize(
    "form,expected",
    [
        (["695"], SetpointFrame("setpoint", 0, 1.0, ref_mm=695.0)),
        (["--by", "-5"], SetpointFrame("setpoint", 0, 1.0, by_mm=-5.0)),
    ],
    ids=["absolute", "relative"],
)
def test_one_frame_is_written_and_the_command_exits_0(tmp_path, form, expected):
    """A reader but no central status (--wait 0): exactly one frame, the one asked for."""
    with FifoReader(tmp_path / "setpoint") as reader:
        assert main(["setpoint", *form, "--fifo-dir", str(tmp_path), "--wait", "0"]) == 0
        frames = reader.read()
    assert len(frames) == 1
    f = frames[0]
    assert (f.ref_mm, f.by_mm, f.src) == (expected.ref_mm, expected.by_mm, "setpoint")
    assert 0 <= time.monotonic() - f.t_send < 5.0
    assert oct(os.stat(tmp_path / "setpoint").st_mode & 0o777) == "0o600"


def test_unconfirmed_within_the_wait_still_exits_0(tmp_path, capsys):
    with FifoReader(tmp_path / "setpoint"):
        assert main(["setpoint", "695", "--fifo-dir", str(tmp_path), "--wait", "0.2"]) == 0
    assert "did not count it within 0.2 s" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv,match",
    [
        (["695", "--by", "-5"], "expected either MM .* or --by ±MM .*found both"),
        ([], "found neither"),
        (["nan"], "MM expected a depth in \\(0, 10000\\] mm, found nan"),
        (["-700"], "MM expected a depth in \\(0, 10000\\] mm, found -700"),
        (["--by", "inf"], "--by expected a finite move"),
        (["695", "--wait", "-1"], "--wait expected >= 0 s"),
    ],
    ids=["both", "neither", "nan", "negative-depth", "inf-move", "negative-wait"],
)
def test_bad_input_exits_78_naming_it(tmp_path, argv, match, caplog):
    assert main(["setpoint", *argv, "--fifo-dir", str(tmp_path)]) == EXIT_CONFIG
    assert any(re.search(match, r.getMessage()) for r in caplog.records)
    assert not (tmp_path / "setpoint").exists()


def test_frame_from_args_checks_locally():
    assert frame_from_args(695.0, None, t_send=2.0) == SetpointFrame("setpoint", 0, 2.0, 695.0)
    with pytest.raises(ConfigError, match="found both"):
        frame_from_args(695.0, 1.0, t_send=2.0)
    with pytest.raises(ConfigError, match="--by expected a finite move"):
        frame_from_args(None, math.nan, t_send=2.0)
