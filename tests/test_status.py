import json
import os
import time

from fusion_svc.status import StatusWriter, collect, read_status


def test_writes_at_1hz(tmp_path):
    w = StatusWriter(tmp_path, "central")
    assert w.update(10.0, state="track")
    assert not w.update(10.5, state="hold")
    assert w.update(11.0, state="hold")
    doc = read_status(tmp_path)["central"]
    assert doc["state"] == "hold" and doc["pid"] == os.getpid() and doc["t_mono"] == 11.0


def test_a_reader_never_sees_a_half_written_status_file(tmp_path):
    """Atomic: while one thread rewrites a large status file as fast as it can, every read of
    it by another parses whole (written in place, readers see it empty or truncated)."""
    import threading

    w = StatusWriter(tmp_path, "central")
    path = tmp_path / "status" / "central.json"
    w.update(0.0, force=True, k=0, pad="x" * 200_000)
    stop = threading.Event()

    def writer():
        k = 0
        while not stop.is_set():
            k += 1
            w.update(float(k), force=True, k=k, pad="x" * (200_000 + k % 7))

    t = threading.Thread(target=writer)
    t.start()
    bad = seen = 0
    try:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                json.loads(path.read_text())
                seen += 1
            except ValueError:
                bad += 1
    finally:
        stop.set()
        t.join()
    assert bad == 0 and seen > 20, (bad, seen)


def test_a_link_planted_at_the_temporary_is_not_written_through(tmp_path):
    w = StatusWriter(tmp_path, "central")
    victim = tmp_path / "victim"
    victim.write_text("keep")
    os.symlink(victim, w.path.with_name(w.path.name + ".tmp"))
    assert w.update(1.0, state="x")
    assert victim.read_text() == "keep" and read_status(tmp_path)["central"]["state"] == "x"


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
