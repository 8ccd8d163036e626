"""A supervised child dies with its parent, even one still starting (fusion_svc/proc.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from fusion_svc.pipes import ensure_fifo
from fusion_svc.proc import PARENT_ENV
from tests.conftest import pid_alive

# a parent that starts `python -m fusion_svc tap …` as the supervisor does, then waits
_PARENT = r"""
import os, subprocess, sys, time
env = dict(os.environ)
if sys.argv[2] == "supervised":
    env[sys.argv[3]] = str(os.getpid())
c = subprocess.Popen([sys.executable, "-m", "fusion_svc", "tap", "command",
                      "--fifo-dir", sys.argv[1]], env=env)
print(c.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("mode", ["supervised", "alone"], ids=["supervised", "alone"])
def test_a_supervised_child_dies_with_its_parent(fifo_dir, mode):
    # `tap` does not watch its parent itself (Lifecycle(watch_parent=False)): only the
    # parent-death signal set by `python -m fusion_svc` under $FUSION_SVC_PARENT ends it
    ensure_fifo(fifo_dir / "command")
    (fifo_dir / "status").mkdir()  # `tap` runs only where a set runs: its status files
    (fifo_dir / "status" / "central.json").write_text("{}")
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, str(fifo_dir), mode, PARENT_ENV],
        stdout=subprocess.PIPE,
        text=True,
    )
    child = int(parent.stdout.readline())
    try:
        time.sleep(1.0)  # the child is starting (importing) or waiting on the pipe
        parent.kill()  # SIGKILL: the parent cannot clean up
        parent.wait()
        deadline = time.monotonic() + (10.0 if mode == "supervised" else 3.0)
        while pid_alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        if mode == "supervised":
            assert not pid_alive(child)
        else:  # not a supervised child: nothing asks it to die (the test's control)
            assert pid_alive(child)
    finally:
        if pid_alive(child):
            os.kill(child, signal.SIGKILL)
