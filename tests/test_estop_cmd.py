"""`fusion-svc estop` and the e-stop flag it writes (fusion_svc.estop)."""

import json
import os
import subprocess
import sys
import time

import pytest

from fusion_svc.estop import flag_path, flag_present, parse_flag, read_flag, write_flag
from fusion_svc.status import read_status


def _estop(fifo_dir, *args):
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", "estop", "--fifo-dir", str(fifo_dir), *args],
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_set_writes_the_flag_and_clear_removes_it_without_an_actuator(fifo_dir):
    r = _estop(fifo_dir, "--vent")
    assert r.returncode == 0, r.stderr
    assert "e-stop set (vent)" in r.stdout and "no actuator status file" in r.stdout
    doc = json.loads(flag_path(fifo_dir).read_text())
    assert doc["mode"] == "vent" and "@" in doc["by"] and doc["t_wall"] > 1.6e9
    assert oct(flag_path(fifo_dir).stat().st_mode & 0o777) == "0o600"
    r = _estop(fifo_dir, "--clear")
    assert r.returncode == 0 and "e-stop cleared" in r.stdout
    assert not flag_present(fifo_dir)
    assert "no e-stop was set" in _estop(fifo_dir, "--clear").stdout


def test_set_signals_the_running_actuator_which_holds(fifo_dir, spawn):
    proc = spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "30")
    end = time.monotonic() + 20
    while "actuator" not in read_status(fifo_dir) and time.monotonic() < end:
        time.sleep(0.05)
    r = _estop(fifo_dir)
    assert r.returncode == 0 and f"SIGUSR1 sent to the actuator (pid {proc.pid})" in r.stdout
    end = time.monotonic() + 5
    while read_status(fifo_dir)["actuator"].get("estop") != "hold" and time.monotonic() < end:
        time.sleep(0.05)
    st = read_status(fifo_dir)["actuator"]
    assert st["state"] == "estop" and st["estops"] == 1
    assert proc.poll() is None  # SIGUSR1 did not kill it
    assert read_flag(fifo_dir).mode == "hold"  # the actuator leaves the flag alone


def test_a_pid_that_is_not_an_actuator_is_not_signalled(fifo_dir):
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (fifo_dir / "status").mkdir()
        (fifo_dir / "status" / "actuator.json").write_text(
            json.dumps({"name": "actuator", "pid": other.pid, "state": "track"})
        )
        r = _estop(fifo_dir)
        assert r.returncode == 0 and "is not a fusion-svc actuator" in r.stdout
        time.sleep(0.2)
        assert other.poll() is None  # SIGUSR1 would have killed it
    finally:
        other.kill()
        other.wait()


def test_a_flag_that_cannot_be_written_fails_loudly(tmp_path):
    r = _estop(tmp_path / "no-such-dir")
    assert r.returncode == 1 and "NOT STOPPED" in r.stderr


@pytest.mark.parametrize(
    "text,mode,problem",
    [
        ('{"mode": "vent", "by": "a@b/1", "t_wall": 1.0}', "vent", ""),
        ('{"mode": "off"}', "hold", "mode expected"),
        ("garbage", "hold", "not JSON"),
        ("[1, 2]", "hold", "expected a JSON object"),
    ],
    ids=["vent", "bad-mode", "not-json", "not-object"],
)
def test_any_flag_is_an_estop_its_content_only_picks_the_mode(text, mode, problem):
    f = parse_flag(text, default_mode="hold")
    assert f.mode == mode and (problem in f.problem if problem else f.problem == "")


def test_a_symlink_or_foreign_flag_still_stops(tmp_path):
    os.symlink(tmp_path / "elsewhere", flag_path(tmp_path))
    assert flag_present(tmp_path)  # dangling, still there
    f = read_flag(tmp_path, default_mode="vent")
    assert f is not None and f.mode == "vent" and "cannot open" in f.problem
    os.unlink(flag_path(tmp_path))
    assert read_flag(tmp_path) is None
    write_flag(tmp_path, "hold", by="me")
    assert read_flag(tmp_path).by == "me"
