"""`fusion-svc status` through the command line: a hint where nothing runs, `stopped` after a
clean stop, the loop in the table and in --json, --watch."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time


def _status(*args: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", "status", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )


def test_status_in_an_empty_directory_exits_non_zero_with_a_hint(tmp_path):
    out = _status("--fifo-dir", str(tmp_path / "nothing"))
    assert out.returncode == 1
    assert f"no fusion-svc set has run in {tmp_path / 'nothing'}" in out.stderr
    assert "--fifo-dir" in out.stderr and "fusion-svc up --sim" in out.stderr
    doc = json.loads(_status("--json", "--fifo-dir", str(tmp_path)).stdout)
    assert set(doc) == {"processes", "loop"} and doc["loop"] is None


def test_status_names_a_running_set_elsewhere(tmp_path, spawn):
    fifo = tmp_path / "elsewhere"
    spawn("actuator", "--fifo-dir", str(fifo), "--duration", "20")
    deadline = time.monotonic() + 20
    while not (fifo / "status" / "actuator.json").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    out = _status("--fifo-dir", str(tmp_path / "wrong"))
    assert out.returncode == 1 and "a set is running with --fifo-dir " in out.stderr
    assert str(fifo) in out.stderr.split("a set is running with --fifo-dir ")[1]
    ok = _status("--fifo-dir", str(fifo))
    assert ok.returncode == 0 and "actuator" in ok.stdout


def test_after_a_clean_stop_status_says_stopped(tmp_path):
    fifo = tmp_path / "fifo"
    run = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "actuator", "--fifo-dir", str(fifo)]
        + ["--duration", "1"],
        capture_output=True,
        timeout=60,
    )
    assert run.returncode == 0
    out = _status("--json", "--fifo-dir", str(fifo))
    assert json.loads(out.stdout)["processes"]["actuator"]["state"] == "stopped"
    assert out.returncode == 1 and "no process of the set is running" in out.stderr


def test_status_watch_redraws_until_ctrl_c(tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", "status", "--watch", "--interval", "0.2"]
        + ["--fifo-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(4.0)
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0
    assert out.count("process            pid") >= 2  # redrawn, not printed once


def test_status_watch_on_a_terminal_redraws_in_place(tmp_path):
    import os
    import pty
    import select as sel

    master, slave = pty.openpty()
    p = subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", "status", "--watch", "--interval", "0.2"]
        + ["--fifo-dir", str(tmp_path)],
        stdout=slave,
        stderr=subprocess.DEVNULL,
    )
    os.close(slave)
    got = b""
    try:
        deadline = time.monotonic() + 20
        while got.count(b"\x1b[H\x1b[J") < 2 and time.monotonic() < deadline:
            if sel.select([master], [], [], 0.5)[0]:
                got += os.read(master, 65536)
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)
        os.close(master)
    assert got.count(b"\x1b[H\x1b[J") >= 2  # cursor home, clear: each view over the last
    assert p.returncode == 0
