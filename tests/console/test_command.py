"""``fusion-svc console`` on the command line: bad options exit 78 naming the option; it
serves, writes its status file and token, and removes the token at a clean stop."""

from __future__ import annotations

import json
import signal
import socket
import stat
import subprocess
import sys
import urllib.request

import pytest

from tests.console.conftest import wait_console

pytest.importorskip("aiohttp", reason="the console extra (aiohttp) is not installed")


def _console(fifo_dir, *args):
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", "console", "--fifo-dir", str(fifo_dir), *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--listen", "8800"], "--listen: expected HOST:PORT"),
        (["--rate", "500"], "--rate: expected 1..60"),
        (["--token-file", "/nonexistent/tok"], "does not exist"),
    ],
    ids=["listen", "rate", "token-file"],
)
def test_bad_options_exit_78(fifo_dir, args, match):
    r = _console(fifo_dir, *args)
    assert r.returncode == 78 and match in r.stderr, r.stderr


def test_address_in_use_exits_78(fifo_dir):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        r = _console(fifo_dir, "--listen", f"127.0.0.1:{s.getsockname()[1]}")
    assert r.returncode == 78 and "cannot bind" in r.stderr, r.stderr


def test_serves_then_stops_cleanly(fifo_dir, spawn):
    p = spawn("console", "--fifo-dir", str(fifo_dir), "--listen", "127.0.0.1:0")
    url, token = wait_console(fifo_dir, p)
    tok = fifo_dir / "console.token"
    assert stat.S_IMODE(tok.stat().st_mode) == 0o600 and len(token) >= 32
    with urllib.request.urlopen(url + "healthz", timeout=10) as r:
        assert json.load(r) == {"ok": True, "watching": False}
    assert url.startswith("http://127.0.0.1:")  # loopback
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=15) == 0
    assert not tok.exists()
    assert json.loads((fifo_dir / "status" / "console.json").read_text())["state"] == "stopped"


def test_loopback_is_the_default():
    from fusion_svc.cli import build_parser

    args = build_parser(["console"]).parse_args(["console"])
    assert args.listen == "127.0.0.1:8800" and args.token_file is None
