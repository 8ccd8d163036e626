"""systemd's notify protocol (fusion_svc/sdnotify.py) on a real datagram socket, and the
status-file heartbeat that carries it (the units' WatchdogSec= relies on it)."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys

import pytest

from fusion_svc.sdnotify import Notifier
from fusion_svc.status import StatusWriter


@pytest.fixture
def notify_socket(tmp_path):
    path = tmp_path / "notify"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    yield s, str(path)
    s.close()


def _messages(sock: socket.socket, *, wait_s: float = 0.0) -> list[str]:
    out = []
    while select.select([sock], [], [], wait_s)[0]:
        out.append(sock.recv(4096).decode())
        wait_s = 0.0 if not out else min(wait_s, 0.05)
    return out


def test_the_heartbeat_is_ready_then_watchdog_then_stopping(notify_socket, tmp_path, monkeypatch):
    sock, path = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    w = StatusWriter(tmp_path, "central")
    assert w.update(10.0, state="track")
    assert not w.update(10.5, state="track")  # not due: no file, no heartbeat
    assert w.update(11.0, state="track")
    assert w.update(11.2, force=True, state="stopped")
    assert _messages(sock) == ["READY=1\nWATCHDOG=1", "WATCHDOG=1", "STOPPING=1"]


def test_a_failed_status_write_still_beats(notify_socket, tmp_path, monkeypatch):
    # the loop is alive; a full disk must not get it killed by systemd's watchdog
    sock, path = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    w = StatusWriter(tmp_path, "actuator")
    os.rmdir(w.dir)
    assert w.update(1.0, state="track") is False and w.errors == 1
    assert _messages(sock) == ["READY=1\nWATCHDOG=1"]


def test_abstract_address_and_no_socket(monkeypatch):
    name = f"fusion-svc-test-{os.getpid()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    try:
        n = Notifier("@" + name)
        assert n.enabled and n.heartbeat() and n.heartbeat()
        assert _messages(s) == ["READY=1\nWATCHDOG=1", "WATCHDOG=1"]
    finally:
        s.close()
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    quiet = Notifier()
    assert not quiet.enabled and not quiet.heartbeat() and quiet.sent == 0
    gone = Notifier("/nonexistent/notify")  # a send that fails is counted, never raised
    assert not gone.heartbeat() and gone.errors == 1


def test_a_real_process_notifies_ready_and_beats(notify_socket, tmp_path):
    sock, path = notify_socket
    fifo = tmp_path / "fifo"
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "actuator", "--fifo-dir", str(fifo)]
        + ["--duration", "2.5"],
        env={**os.environ, "NOTIFY_SOCKET": path},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    got = _messages(sock)
    assert got[0] == "READY=1\nWATCHDOG=1" and got[-1] == "STOPPING=1"
    assert got.count("WATCHDOG=1") >= 1  # at 1 Hz
