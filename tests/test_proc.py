"""Tests of fusion_svc/proc.py's settle (priority, gc.freeze), in a child process: both
change the whole process."""

import json
import os
import subprocess
import sys

_CHILD = """
import gc, json, os, sys
from fusion_svc import proc
before = os.getpriority(os.PRIO_PROCESS, 0)
out = proc.settle(sys.argv[1])
print(json.dumps({"before": before, "out": out, "frozen": gc.get_freeze_count(),
                  "nice": os.getpriority(os.PRIO_PROCESS, 0)}))
"""


def _settle(name, *, preexec=None):
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, name],
        capture_output=True,
        text=True,
        timeout=60,
        env=os.environ | {"PYTHONPATH": os.getcwd()},
        preexec_fn=preexec,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_settle_freezes_the_start_up_objects_and_lowers_nice_where_permitted():
    r = _settle("actuator")
    assert r["frozen"] > 1000 and r["out"]["gc_frozen"] == r["frozen"]
    if os.geteuid() == 0:  # root may lower the nice value
        assert r["nice"] == -10 and r["out"]["nice"] == -10
    else:
        assert r["out"]["nice"] in (None, r["before"])


def test_settle_leaves_other_processes_at_their_priority():
    r = _settle("tracker.xbox360")
    assert r["nice"] == r["before"] and r["out"]["nice"] == r["before"]


def test_raise_priority_without_permission_goes_on_at_its_priority(monkeypatch, caplog):
    from fusion_svc import proc

    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    caplog.set_level("INFO", logger="fusion_svc.proc")
    monkeypatch.setattr(proc.os, "getpriority", lambda *a: 0)
    monkeypatch.setattr(proc.os, "setpriority", refuse)
    assert proc.raise_priority("central") is None
    assert "nice -8 not permitted" in caplog.text
