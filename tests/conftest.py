"""Shared fixtures: temp pipe directories, child processes that are always reaped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data" / "srs2015"


@pytest.fixture(autouse=True)
def _the_test_process_stays_an_ordinary_process():
    """A loop run in-process (the actuator's and central's loop tests) calls ``proc.settle``,
    which may make this process SCHED_FIFO (as root) and lower its nice value: put both back
    after each test, so that the rest of the suite, and every child it starts, runs at the
    normal policy."""
    policy, nice = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
    yield
    if os.sched_getscheduler(0) != policy:
        os.sched_setscheduler(0, policy, os.sched_param(0))
    if os.getpriority(os.PRIO_PROCESS, 0) != nice:
        os.setpriority(os.PRIO_PROCESS, 0, nice)


@pytest.fixture
def fifo_dir(tmp_path: Path) -> Path:
    d = tmp_path / "fifo"
    d.mkdir(mode=0o700)
    return d


@pytest.fixture
def spawn():
    """Start ``python -m fusion_svc ARGS`` children; every one is killed and reaped at the end."""
    procs: list[subprocess.Popen] = []

    def _spawn(*args: str, **kw) -> subprocess.Popen:
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen([sys.executable, "-m", "fusion_svc", *args], **kw)
        procs.append(p)
        return p

    yield _spawn
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def shared_data(*parts: str) -> Path:
    """Path into ../shared/data/srs2015, or skip the test saying why."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(
            f"real testbed data not present at {p} (it lives in ../shared, beside a "
            f"checkout; a fresh clone does not have it)"
        )
    return p


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
