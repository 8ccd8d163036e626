import json
import os

from fusion_svc.status import StatusWriter, collect, read_status


def test_writes_at_1hz_atomically(tmp_path):
    w = StatusWriter(tmp_path, "central")
    assert w.update(10.0, state="track")
    assert not w.update(10.5, state="hold")
    assert w.update(11.0, state="hold")
    doc = read_status(tmp_path)["central"]
    assert doc["state"] == "hold" and doc["pid"] == os.getpid() and doc["t_mono"] == 11.0


def test_write_failure_is_counted_not_raised(tmp_path, caplog):
    w = StatusWriter(tmp_path, "actuator")
    os.chmod(w.dir, 0o500)
    try:
        if os.geteuid() == 0:  # root ignores permissions: remove the directory instead
            os.chmod(w.dir, 0o700)
            os.rmdir(w.dir)
        assert w.update(1.0, state="x") is False
        assert w.update(2.0, state="x") is False
    finally:
        if w.dir.exists():
            os.chmod(w.dir, 0o700)
    assert w.errors == 2
    assert len([m for m in caplog.messages if "cannot write" in m]) == 1


def test_collect_marks_dead_pids(tmp_path):
    w = StatusWriter(tmp_path, "tracker.xbox360")
    w.update(1.0, state="tracking")
    p = tmp_path / "status" / "tracker.xbox360.json"
    doc = json.loads(p.read_text())
    doc["pid"] = 2**22 + 12345  # no such process
    p.write_text(json.dumps(doc))
    rows = collect(tmp_path, cpu_interval_s=0.0)["processes"]
    assert rows["tracker.xbox360"]["state"] == "dead"
    assert rows["central"]["state"] == "absent"


def test_due_says_whether_update_would_write(tmp_path):
    w = StatusWriter(tmp_path, "actuator", period_s=1.0)
    assert w.due(10.0)  # never written
    assert w.update(10.0, state="x")
    assert not w.due(10.5) and not w.update(10.5, state="x")
    assert w.due(11.0) and w.update(11.0, state="x")
    assert w.update(11.25, force=True, state="stopped")  # a forced write restarts the period
    assert not w.due(12.0) and w.due(12.25) and w.next_due == 12.25
