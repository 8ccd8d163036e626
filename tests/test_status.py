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


def _write(tmp_path, name, pid, **fields):
    """A status file of ``name`` as if process ``pid`` wrote it."""
    w = StatusWriter(tmp_path, name)
    w.update(1.0, **fields)
    p = tmp_path / "status" / f"{name}.json"
    doc = json.loads(p.read_text())
    doc["pid"] = pid
    p.write_text(json.dumps(doc))


_GONE = 2**22 + 12345  # no such process


def test_a_clean_stop_says_stopped_a_silent_death_says_dead(tmp_path):
    _write(tmp_path, "actuator", _GONE, state="stopped")  # the process said so at its end
    _write(tmp_path, "central", _GONE, state="track")  # it died without a word
    _write(tmp_path, "tracker.xbox360", _GONE, state="tracking")  # the supervisor stopped it
    _write(tmp_path, "tracker.kinect_v2", _GONE, state="tracking")  # it gave up
    children = {
        "tracker.xbox360": {"state": "stopped"},
        "tracker.kinect_v2": {"state": "fatal"},
        "central": {"state": "up"},
    }
    _write(tmp_path, "supervisor", _GONE, state="stopping", children=children)
    doc = collect(tmp_path, cpu_interval_s=0.0)
    states = {n: r["state"] for n, r in doc["processes"].items()}
    assert states == {
        "actuator": "stopped",
        "central": "dead",
        "tracker.xbox360": "stopped",
        "tracker.kinect_v2": "fatal",
    }
    assert doc["running"] == 0 and doc["seen"]


def test_a_reused_pid_is_not_the_process(tmp_path):
    # our own pid, but the status file's process started long before this one: the pid was
    # reused by a later process, and the file's process is gone
    w = StatusWriter(tmp_path, "central")
    w.started_wall = time.time() - 10 * 86400.0
    w.update(1.0, state="track")
    assert collect(tmp_path, cpu_interval_s=0.0)["processes"]["central"]["state"] == "dead"
    w.started_wall = time.time()
    w.update(2.0, state="track")
    row = collect(tmp_path, cpu_interval_s=0.0)["processes"]["central"]
    assert row["state"] == "track" and row["rss_mb"] > 0


def _loop_files(**central):
    now = 1000.0
    c = {
        "state": "track",
        "wall": now - 0.5,
        "fused": {"x": [701.234, -0.1], "P": [[0.25, 0.0], [0.0, 1.0]], "sensors": ["kinect_v2"]},
        "ref_mm": 700.0,
        "track_mm": 700.5,
        "u_mA": 12.5,
        "beam_hold": True,
        "reason": "cameras disagree: xbox360 − kinect_v2 ≈ +6.0 mm",
        "healthy": ["xbox360", "kinect_v2"],
    } | central
    return now, {
        "central": c,
        "actuator": {"state": "track", "inlet_mA": 112.5, "outlet_mA": 0.0},
        "tracker.xbox360": {"state": "tracking", "fps": 29.9},
        "tracker.kinect_v2": {"state": "searching", "fps": 30.1},
    }


def test_the_loop_from_the_status_files():
    from fusion_svc.status import loop_summary

    now, files = _loop_files()
    loop = loop_summary(files, now_wall=now)
    assert loop["depth_mm"] == 701.23 and loop["sigma_mm"] == 0.5
    assert (loop["ref_mm"], loop["track_mm"], loop["command_mA"]) == (700.0, 700.5, 12.5)
    assert loop["mode"] == "track" and loop["beam_hold"] and "disagree" in loop["reason"]
    assert loop["applied"] == {"state": "track", "inlet_mA": 112.5, "outlet_mA": 0.0}
    assert loop["cameras"]["xbox360"] == {
        "state": "tracking",
        "fps": 29.9,
        "healthy": True,
        "fused": False,
    }
    assert loop["cameras"]["kinect_v2"]["fused"] and not loop["stale"]
    assert loop_summary({}, now_wall=now) is None  # no central: no loop
    now, files = _loop_files(state="hold", fused=None, wall=990.0)
    held = loop_summary(files, now_wall=now)
    assert held["depth_mm"] is None and held["sigma_mm"] is None and held["stale"]


def test_the_loop_table_says_each_value():
    from fusion_svc.status import loop_summary
    from fusion_svc.status_cmd import format_loop

    now, files = _loop_files()
    text = format_loop(loop_summary(files, now_wall=now))
    for part in (
        "mode track",
        "701.2 mm ± 0.50 (1σ)",
        "set-point    700.0 mm (tracking 700.5 mm)",
        "+12.5 mA; applied: track, inlet 112.5 mA, outlet 0.0 mA",
        "HELD: cameras disagree",
        "xbox360      tracking, 30 fps, healthy",
        "kinect_v2    searching, 30 fps, fused",
    ):
        assert part in text, (part, text)
    assert format_loop(None) == "loop: no status from central"


def test_the_beam_line_follows_the_permit_central_sends():
    """The tick's own hold is not all: central also withholds the permit for the actuator's
    health or the e-stop (central/interlock.py). `status` showed "permitted" from the tick's
    ``beam_hold`` while the permit sent was withheld; it shows the permit now."""
    from fusion_svc.status import loop_summary
    from fusion_svc.status_cmd import format_loop

    stale = "the actuator's frames are 1.2 s old (> 0.5 s)"
    now, files = _loop_files(
        beam_hold=False, reason="", permit=False, beam_reason="actuator", beam_detail=stale
    )
    loop = loop_summary(files, now_wall=now)
    assert loop["permit"] is False and loop["beam_hold"] is False
    assert f"beam         HELD: {stale}" in format_loop(loop)
    now, files = _loop_files(beam_hold=False, reason="", permit=True, beam_reason="ok")
    assert "beam         permitted" in format_loop(loop_summary(files, now_wall=now))
    # before the first permit (or an older central without the key): the tick's hold
    now, files = _loop_files(beam_hold=False, reason="")
    assert loop_summary(files, now_wall=now)["permit"] is None
    assert "beam         permitted" in format_loop(loop_summary(files, now_wall=now))
