"""The process table from status files and psutil, and the events read from its changes."""

from __future__ import annotations

import json
import os
import time

from fusion_svc.console.procs import ProcessTable, derive_events, dropped_counts, refused_counts


def _write(fifo_dir, name, **fields):
    d = fifo_dir / "status"
    d.mkdir(exist_ok=True)
    doc = {"pid": os.getpid(), "wall": time.time(), "t_mono": time.monotonic()} | fields
    (d / f"{name}.json").write_text(json.dumps(doc))


def test_table_joins_status_files_and_psutil(fifo_dir):
    _write(fifo_dir, "tracker.xbox360", state="tracking", sensor="xbox360", fps=29.7, dropped=3)
    _write(fifo_dir, "central", state="track", ticks=100, t_mono=10.0, commands_dropped=1)
    _write(fifo_dir, "actuator", state="track", wall=time.time() - 10)
    _write(fifo_dir, "supervisor", restarts={"central": 2})
    t = ProcessTable(fifo_dir)
    rows = t.refresh()
    assert list(rows)[:4] == ["tracker.xbox360", "tracker.kinect_v2", "central", "actuator"]
    assert "supervisor" not in rows
    x = rows["tracker.xbox360"]
    assert x["state"] == "tracking" and x["fps"] == 29.7 and x["dropped"] == 3
    assert x["pid"] == os.getpid() and x["rss_mb"] > 1 and x["cpu_percent"] is None  # first look
    assert rows["tracker.kinect_v2"]["state"] == "absent"
    assert rows["actuator"]["state"].startswith("stale")
    assert rows["central"]["restarts"] == 2 and rows["central"]["fps"] is None
    _write(fifo_dir, "central", state="track", ticks=121, t_mono=11.0)
    rows = t.refresh()
    assert rows["central"]["fps"] == 21.0  # ticks per second between two files
    assert rows["central"]["cpu_percent"] is not None


def test_dead_pid_is_shown_dead(fifo_dir):
    _write(fifo_dir, "central", state="track", pid=2**22 + 12345)
    assert ProcessTable(fifo_dir).refresh()["central"]["state"] == "dead"


def test_counts_from_status_keys():
    st = {"sensor": "kinect_v2", "dropped": 2, "rejected": {"a": 1, "b": 2}, "commands_stale": 4}
    assert dropped_counts(st) == {"track.kinect_v2": 2}
    assert refused_counts(st) == {"rejected": 3, "commands_stale": 4}


def test_events_restarts_states_refusals_reasons():
    row = {"pid": 1, "state": "tracking", "restarts": 0}
    prev = {"tracker.xbox360": row, "central": {"pid": 5, "state": "track", "restarts": 0}}
    cur = {
        "tracker.xbox360": row | {"pid": 2, "restarts": 1},
        "central": {"pid": 5, "state": "hold", "restarts": 0},
    }
    pf = {"central": {"reason": "", "rejected": {"track.xbox360": 1}, "setpoints_refused": 0}}
    cf = {
        "central": {
            "reason": "disagree: 3.1 mm",
            "rejected": {"track.xbox360": 4},
            "setpoints_refused": 1,
            "setpoint_last_refusal": "beyond the largest step",
        }
    }
    ev = [t for _, t in derive_events(prev, cur, pf, cf)]
    assert "tracker.xbox360 restarted (restart #1)" in ev
    assert "central: track → hold" in ev
    assert "central: 3 frame(s) refused (rejected)" in ev
    assert "central: disagree: 3.1 mm" in ev
    assert "set-point refused: beyond the largest step" in ev
    # the same situation with other numbers is not news
    cf2 = {"central": cf["central"] | {"reason": "disagree: 3.4 mm"}}
    assert not [t for _, t in derive_events(cur, cur, cf, cf2) if "disagree" in t]
    assert derive_events({}, cur, {}, cf) == []  # the first look has no "before"
