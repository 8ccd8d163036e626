"""The supervisor's policy, with real child processes."""

import os
import signal
import time

from fusion_svc.errors import EXIT_CONFIG
from fusion_svc.status import read_status
from fusion_svc.supervisor import ChildSpec, Supervisor, default_specs
from tests.conftest import pid_alive


def test_killed_child_restarts_alone_and_flapping_child_goes_fatal(fifo_dir):
    specs = [
        ChildSpec("actuator", ("actuator", "--fifo-dir", str(fifo_dir)), essential=True),
        # a usage error (exit 2) at once, every time: a child that cannot start
        ChildSpec("tracker.flappy", ("--no-such-option",)),
    ]
    events = {}

    def tick(sup):
        t = time.monotonic() - sup.t_start
        tab = sup.table()
        if "killed" not in events and t > 2.0 and tab["actuator"]["pid"]:
            events["killed"] = tab["actuator"]["pid"]
            events["t_kill"] = time.monotonic()
            os.kill(tab["actuator"]["pid"], signal.SIGKILL)
        if (
            "killed" in events
            and "back" not in events
            and tab["actuator"]["pid"] not in (None, events["killed"])
        ):
            events["back"] = time.monotonic() - events["t_kill"]

    sup = Supervisor(
        specs,
        fifo_dir=fifo_dir,
        duration_s=7.0,
        startsecs=1.0,
        max_fails=3,
        on_tick=tick,
        status_line=False,
    )
    assert sup.run() == 0
    tab = sup.table()
    assert tab["actuator"]["restarts"] == 1 and events["back"] < 2.0
    assert not pid_alive(events["killed"])
    assert tab["tracker.flappy"]["state"] == "fatal" and tab["tracker.flappy"]["restarts"] == 2
    assert all(r["pid"] is None for r in tab.values())  # everything reaped


def test_bad_config_is_fatal_at_once_and_stops_the_set(fifo_dir, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[central]\nts_s = 'fast'\n")
    specs = default_specs(str(fifo_dir), config=str(bad), sim=True)
    sup = Supervisor(specs, fifo_dir=fifo_dir, duration_s=20.0, status_line=False)
    t0 = time.monotonic()
    assert sup.run() == EXIT_CONFIG
    assert time.monotonic() - t0 < 15.0
    assert sup.table()["actuator"]["state"] in ("fatal", "stopped")
    assert all(r["restarts"] == 0 for r in sup.table().values())


def test_default_specs_start_order_and_args(fifo_dir):
    specs = default_specs(str(fifo_dir), config=None, sim=True, central_args=("--ref-mm", "700"))
    assert [s.name for s in specs] == [
        "actuator",
        "central",
        "tracker.xbox360",
        "tracker.kinect_v2",
    ]
    assert specs[0].argv[:3] == ("actuator", "--backend", "sim")
    assert "--ref-mm" in specs[1].argv and specs[2].argv[:5] == (
        "tracker",
        "--sensor",
        "xbox360",
        "--source",
        "sim",
    )
    assert [s.name for s in default_specs(str(fifo_dir), config=None, sim=True, central=False)] == [
        "actuator",
        "tracker.xbox360",
        "tracker.kinect_v2",
    ]


def test_clean_exit_is_not_restarted(fifo_dir):
    # a short command that succeeds (exit 0): it finished, nothing to restart
    specs = [ChildSpec("tracker.done", ("check-config", "--sim", "--only", "actuator"))]
    sup = Supervisor(specs, fifo_dir=fifo_dir, duration_s=4.0, status_line=False)
    assert sup.run() == 0
    row = sup.table()["tracker.done"]
    assert row["state"] == "exited" and row["restarts"] == 0 and row["last_exit"] == 0
    # its last status file says it stopped (after the children), not "stopping"
    assert read_status(fifo_dir)["supervisor"]["state"] == "stopped"


def test_hung_child_is_killed_and_restarted(fifo_dir):
    specs = [ChildSpec("actuator", ("actuator", "--fifo-dir", str(fifo_dir)), essential=True)]
    events = {}

    def tick(sup):
        row = sup.table()["actuator"]
        if "stopped" not in events and row["state"] == "up":
            events["stopped"] = row["pid"]
            os.kill(row["pid"], signal.SIGSTOP)  # alive, but its loop no longer runs
        if "stopped" in events and row["pid"] not in (None, events["stopped"]):
            events["new"] = row["pid"]

    sup = Supervisor(
        specs,
        fifo_dir=fifo_dir,
        duration_s=12.0,
        startsecs=1.5,
        hang_s=2.0,
        on_tick=tick,
        status_line=False,
    )
    sup.run()
    assert "new" in events and sup.table()["actuator"]["restarts"] == 1
    assert not pid_alive(events["stopped"])


def test_status_fields_are_built_only_when_the_file_is_due(fifo_dir, monkeypatch):
    # the loop turns every 0.1 s; the status file is written at 1 Hz, and its fields (the
    # child table) are built for those writes only
    turns, built, writes = [], [], []
    sup = Supervisor(
        [], fifo_dir=fifo_dir, duration_s=1.5, status_line=False, on_tick=lambda s: turns.append(1)
    )
    table, update = sup.table, sup.status.update
    monkeypatch.setattr(sup, "table", lambda: built.append(1) or table())
    monkeypatch.setattr(
        sup.status, "update", lambda now, **kw: update(now, **kw) and not writes.append(now)
    )
    assert sup.run() == 0
    assert 2 <= len(writes) <= 3 < len(turns)  # the first turn, maybe t + 1 s, the final one
    assert len(built) == len(writes)


def test_a_child_that_crashes_after_starting_is_a_crash_loop_and_goes_fatal(fifo_dir, tmp_path):
    """A child that lives past startsecs and then dies, again and again, reset its failure
    count each time and restarted forever; now 5 deaths within the crash window are FATAL."""
    other = tmp_path / "other"  # its own pipe directory: a second actuator beside the first
    specs = [
        ChildSpec("actuator", ("actuator", "--fifo-dir", str(fifo_dir)), essential=True),
        ChildSpec("tracker.crashy", ("actuator", "--fifo-dir", str(other))),
    ]
    deaths = []

    def tick(sup):
        c = sup.children["tracker.crashy"]
        if c.proc is not None and c.state == "up" and time.monotonic() - c.started_at > 0.4:
            deaths.append(c.proc.pid)
            os.kill(c.proc.pid, signal.SIGKILL)  # it "crashes" each time after starting

    sup = Supervisor(
        specs,
        fifo_dir=fifo_dir,
        duration_s=12.0,
        startsecs=0.2,
        on_tick=tick,
        status_line=False,
        crash_window_s=60.0,
        max_crashes=5,
    )
    sup.run()
    tab = sup.table()
    assert tab["tracker.crashy"]["state"] == "fatal"
    assert len(deaths) == 5
    assert tab["actuator"]["state"] in ("up", "stopped")  # the rest of the set kept running


def test_a_child_that_never_writes_its_status_is_killed(fifo_dir):
    """A child hung before its first status file was never killed (the heartbeat check
    looked only at children already up with a status file); now it is, after
    start_timeout_s, and restarted."""
    from fusion_svc.pipes import ensure_fifo
    from fusion_svc.status import StatusWriter

    ensure_fifo(fifo_dir / "command")
    # `tap` runs until stopped and writes no status file: a child stuck before its first one.
    # It refuses a directory with no status file at all, and the supervisor writes its own only
    # after its first loop (a race a CI run lost: the tap exited 78), so one is there first.
    StatusWriter(fifo_dir, "central").update(time.monotonic(), force=True, state="track")
    specs = [ChildSpec("tracker.silent", ("tap", "command", "--fifo-dir", str(fifo_dir)))]
    sup = Supervisor(
        specs,
        fifo_dir=fifo_dir,
        duration_s=6.0,
        startsecs=0.5,
        status_line=False,
        start_timeout_s=2.0,
    )
    sup.run()
    assert sup.table()["tracker.silent"]["restarts"] >= 1


def test_a_tracker_config_error_ends_the_set_with_78(fifo_dir, tmp_path, caplog):
    """A tracker that exits 78 (a camera library missing, a bad setting) cannot be fixed by
    a restart: `up` stops the set and exits 78 (the documented choice), at once."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\ndownsampel = 2.0\n")
    specs = [
        ChildSpec("actuator", ("actuator", "--fifo-dir", str(fifo_dir)), essential=True),
        ChildSpec("tracker.xbox360", ("check-config", "--config", str(bad))),
    ]
    sup = Supervisor(specs, fifo_dir=fifo_dir, duration_s=30.0, status_line=False)
    t0 = time.monotonic()
    assert sup.run() == EXIT_CONFIG
    assert time.monotonic() - t0 < 20.0
    tab = sup.table()
    assert tab["tracker.xbox360"]["state"] == "fatal" and tab["tracker.xbox360"]["restarts"] == 0
    assert tab["actuator"]["state"] == "stopped" and tab["actuator"]["pid"] is None
    assert [m for m in caplog.messages if "configuration error (exit 78)" in m]


def test_no_camera_left_is_said_in_the_status_file(fifo_dir):
    from fusion_svc.status import read_status

    specs = [
        ChildSpec("actuator", ("actuator", "--fifo-dir", str(fifo_dir)), essential=True),
        ChildSpec("tracker.flappy", ("--no-such-option",)),  # exit 2, every time
    ]
    seen = []
    sup = Supervisor(
        specs,
        fifo_dir=fifo_dir,
        duration_s=6.0,
        startsecs=1.0,
        max_fails=2,
        status_line=False,
        on_tick=lambda s: seen.append(s.no_camera),
    )
    assert sup.run() == 0
    assert sup.no_camera and not seen[0] and seen[-1]
    assert read_status(fifo_dir)["supervisor"]["no_camera"] is True


def test_children_get_the_parent_pid_and_not_the_notify_socket(fifo_dir, monkeypatch):
    from fusion_svc.proc import PARENT_ENV

    monkeypatch.setenv("NOTIFY_SOCKET", "/run/systemd/notify")
    sup = Supervisor([], fifo_dir=fifo_dir, status_line=False)
    assert sup._env[PARENT_ENV] == str(os.getpid()) and "NOTIFY_SOCKET" not in sup._env
