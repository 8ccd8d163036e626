"""Tests of fusion_svc/proc.py's settle (priority, gc.freeze), in a child process: both
change the whole process."""

import json
import os
import subprocess
import sys

import pytest

from fusion_svc import proc

_CHILD = """
import gc, json, os, subprocess, sys
from fusion_svc import proc
out = proc.settle(sys.argv[1])
child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                       capture_output=True, text=True).stdout
print(json.dumps({"out": out, "frozen": gc.get_freeze_count(),
                  "policy": os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
                  "child_policy": int(child), "nice": os.getpriority(os.PRIO_PROCESS, 0)}))
"""


def _settle(name):
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, name],
        capture_output=True,
        text=True,
        timeout=60,
        env=os.environ | {"PYTHONPATH": os.getcwd()},
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _rt_permitted():
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:  # try in a throw-away child
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except PermissionError:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


def test_settle_freezes_the_start_up_objects_and_raises_the_priority():
    r = _settle("actuator")
    assert r["frozen"] > 1000 and r["out"]["gc_frozen"] == r["frozen"]
    if _rt_permitted():
        assert r["out"]["priority"] == "fifo:20" and r["policy"] == os.SCHED_FIFO
        # never inherited: a CPU-bound child at a real-time policy would starve the machine
        assert r["child_policy"] == os.SCHED_OTHER
    else:
        assert r["out"]["priority"].startswith("nice:")


def test_settle_leaves_other_processes_at_their_priority():
    r = _settle("tracker.xbox360")
    assert r["policy"] == os.SCHED_OTHER and r["out"]["priority"] == f"nice:{r['nice']}"


@pytest.fixture
def refused(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(proc.os, "sched_getscheduler", lambda pid: os.SCHED_OTHER)
    monkeypatch.setattr(proc.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(proc.os, "getpriority", lambda *a: 0)
    return refuse


def test_without_real_time_the_nice_value_is_lowered(refused, monkeypatch):
    set_to = []
    monkeypatch.setattr(proc.os, "setpriority", lambda which, who, v: set_to.append(v))
    assert proc.raise_priority("central") == "nice:-8" and set_to == [-8]


def test_without_any_permission_it_goes_on_at_its_priority(refused, monkeypatch, caplog):
    caplog.set_level("INFO", logger="fusion_svc.proc")
    monkeypatch.setattr(proc.os, "setpriority", refused)
    assert proc.raise_priority("central") == "nice:0"
    assert "neither SCHED_FIFO nor nice -8 permitted" in caplog.text


def test_a_policy_given_by_the_unit_file_is_kept(monkeypatch):
    monkeypatch.setattr(proc.os, "sched_getscheduler", lambda pid: os.SCHED_RR)
    monkeypatch.setattr(proc.os, "sched_getparam", lambda pid: os.sched_param(7))
    assert proc.raise_priority("actuator") == "rr:7"
