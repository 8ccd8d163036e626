import errno
import json
import os
import subprocess
import sys

import pytest

from fusion_svc import wire
from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.record import Recorder
from fusion_svc.recording import read_recording
from fusion_svc.sim.world import WorldState, WorldWriter, world_path
from tests.test_wire import command, track


def test_recorder_captures_taps_and_world_without_stealing(fifo_dir, tmp_path):
    out = tmp_path / "run.msgpack"
    rec = Recorder(fifo_dir, out)
    r = FifoReader(fifo_dir / "track.xbox360")
    w = FifoWriter(fifo_dir / "track.xbox360")
    ww = WorldWriter(world_path(fifo_dir))
    ww.write(WorldState(t=1.0, depth_mm=700.0))
    for _ in range(5):
        w.send(track(seq=w.next_seq))
    rec.poll(0.1)
    assert len(r.read()) == 5  # the real reader got every frame
    rec.close()
    records, dec = read_recording(out)
    pipes = [x["pipe"] for x in records]
    assert pipes.count("track.xbox360") == 5 and pipes.count("world") == 1
    assert wire.from_map(records[0]["frame"]).seq == 0
    assert dec.garbage_bytes == 0


def test_decode_prints_json_lines_and_survives_garbage(tmp_path):
    f = tmp_path / "stream.bin"
    f.write_bytes(wire.encode(track()) + b"\x00\xffjunk" + wire.encode(command()))
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "decode", str(f)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert [x["type"] for x in lines] == ["track", "command"]
    assert "garbage" in out.stderr


def test_decode_missing_file_is_a_clear_error(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "decode", str(tmp_path / "no")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78 and "cannot open" in out.stderr


def test_export_and_replay_round_trip(fifo_dir, tmp_path):
    from fusion_svc.wire import pack_map, to_json_dict

    rec = tmp_path / "run.msgpack"
    with open(rec, "wb") as f:
        for i in range(3):
            f.write(
                pack_map(
                    {
                        "pipe": "track.xbox360",
                        "t_rx": 10.0 + 0.01 * i,
                        "frame": to_json_dict(track(seq=i)),
                    }
                )
            )
        f.write(pack_map({"pipe": "command", "t_rx": 10.05, "frame": to_json_dict(command())}))
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "export", str(rec), "--out", str(tmp_path / "csv")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    lines = (tmp_path / "csv" / "track.xbox360.csv").read_text().splitlines()
    assert len(lines) == 4 and "x[0]" in lines[0] and "P[1][1]" in lines[0]
    r = FifoReader(fifo_dir / "track.xbox360")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "fusion_svc",
            "replay",
            str(rec),
            "--fifo-dir",
            str(fifo_dir),
            "--speed",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert [f.seq for f in r.read()] == [0, 1, 2]


def test_recorder_survives_a_writer_restart(fifo_dir, tmp_path):
    out = tmp_path / "run.msgpack"
    rec = Recorder(fifo_dir, out, world=False, status=False)
    FifoReader(fifo_dir / "track.xbox360")  # a real reader, so the writers connect
    w = FifoWriter(fifo_dir / "track.xbox360")
    for _ in range(3):
        w.send(track(seq=w.next_seq))
    rec.poll(0.1)
    w.close()  # the tracker dies ...
    rec.poll(0.05)
    w2 = FifoWriter(fifo_dir / "track.xbox360")  # ... and is restarted
    for _ in range(2):
        w2.send(track(seq=w2.next_seq))
    rec.poll(0.1)
    rec.close()
    records, _ = read_recording(out)
    assert [r["frame"]["seq"] for r in records] == [0, 1, 2, 0, 1]


class _FullDisk:
    """A file that takes ``room`` bytes, then fails as a full disk does (a short write, then
    ENOSPC)."""

    def __init__(self, f, room):
        self.f, self.room, self.closed = f, room, False

    def write(self, data):
        if self.room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = self.f.write(bytes(data[: self.room]))
        self.room -= n
        return n

    def close(self):
        self.closed = True
        self.f.close()


def test_full_disk_stops_cleanly_and_the_file_stays_readable(fifo_dir, tmp_path, caplog):
    out = tmp_path / "run.msgpack"
    rec = Recorder(fifo_dir, out, world=False, status=False)
    w = FifoWriter(fifo_dir / "track.xbox360", tap=True)
    one = len(wire.pack_map({"pipe": "track.xbox360", "t_rx": 1.0, "frame": {}}))
    rec._f = _FullDisk(rec._f, room=3 * 400 + one)  # room for a few records and a part
    for i in range(20):  # no real reader: the frames reach only the tap
        w.send(track(seq=i))
        rec.poll(0.05)
    assert rec.failed is not None and "No space left" in rec.failed
    assert "readable up to its last whole record" in caplog.text
    n_ok = rec.records["track.xbox360"]
    assert 0 < n_ok < 20
    assert rec.poll(0.0) == 0  # stopped: writes nothing more, raises nothing
    rec.close()
    records, dec = read_recording(out)
    assert len(records) == n_ok and dec.pending > 0  # whole records, then half of one
    assert [r["frame"]["seq"] for r in records] == list(range(n_ok))
    # recording again into the same file: the half record is cut off first, so what is
    # appended stays readable
    rec2 = Recorder(fifo_dir, out, world=False, status=False)
    w.send(track(seq=12345))
    rec2.poll(0.1)
    rec2.close()
    records, dec = read_recording(out)
    seqs = [r["frame"]["seq"] for r in records]
    assert dec.pending == 0 and dec.garbage_bytes == 0 and dec.rejected == 0
    # the old whole records, then what waited in the tap meanwhile and the new frame
    assert seqs[:n_ok] == list(range(n_ok)) and seqs[-1] == 12345


def test_status_files_are_recorded_when_they_change(fifo_dir, tmp_path):
    from fusion_svc.report import process_figures
    from fusion_svc.status import StatusWriter

    out = tmp_path / "run.msgpack"
    st = StatusWriter(fifo_dir, "actuator")
    st.update(1.0, state="track", latency_ms={"p50": 12.0, "p99": 30.0})
    rec = Recorder(fifo_dir, out, world=False, status_period_s=0.0)
    rec.poll(0.0)
    rec.poll(0.0)  # unchanged: not recorded again
    st.update(3.0, state="track", latency_ms={"p50": 11.0, "p99": 29.0})
    rec.poll(0.0)
    rec.close()
    records, _ = read_recording(out)
    status = [r for r in records if r["pipe"] == "status"]
    assert len(status) == 2 and status[0]["frame"]["name"] == "actuator"
    assert json.loads(status[1]["frame"]["doc"])["latency_ms"]["p50"] == 11.0
    assert process_figures(records, [])["latency_ms"] == {"p50": 11.0, "p99": 29.0}


def _tap(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", "tap", "command", "--duration", "0.5", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )


def test_tap_never_creates_a_pipe_directory_and_says_no_set_runs_there(tmp_path, monkeypatch):
    env = dict(os.environ, FUSION_SVC_FIFO_DIR=str(tmp_path / "elsewhere"))
    missing = tmp_path / "nope"
    out = _tap("--fifo-dir", str(missing), env=env)
    assert out.returncode == 78
    assert f"no pipe directory {missing}" in out.stderr
    assert f"$FUSION_SVC_FIFO_DIR is {tmp_path / 'elsewhere'}" in out.stderr
    assert not missing.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    out = _tap("--fifo-dir", str(empty), env=env)
    assert out.returncode == 78 and "has no pipe 'command'" in out.stderr
    assert list(empty.iterdir()) == []


def test_tap_names_where_a_set_was_last_seen(fifo_dir, tmp_path):
    from fusion_svc.status import StatusWriter

    FifoWriter(fifo_dir / "command")  # pipes, but no status files: no set has run here
    out = _tap("--fifo-dir", str(fifo_dir), env=dict(os.environ, FUSION_SVC_FIFO_DIR=""))
    assert out.returncode == 78 and "no status files" in out.stderr
    running = tmp_path / "running"
    StatusWriter(running, "central").update(1.0, state="track")
    env = dict(os.environ, FUSION_SVC_FIFO_DIR=str(running))
    out = _tap("--fifo-dir", str(fifo_dir), env=env)
    assert out.returncode == 78 and f"a set was last seen in {running}" in out.stderr
    StatusWriter(fifo_dir, "central").update(1.0, state="track")
    out = _tap("--fifo-dir", str(fifo_dir), env=env)  # a set is there: it waits, then ends
    assert out.returncode == 0, out.stderr


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_record_on_a_full_disk_stops_with_a_message_and_exit_1(fifo_dir):
    from fusion_svc.status import StatusWriter

    StatusWriter(fifo_dir, "central").update(1.0, state="track")  # a record at once
    out = subprocess.run(
        [
            sys.executable, "-m", "fusion_svc", "record", "--fifo-dir", str(fifo_dir),
            "--out", "/dev/full", "--duration", "20",
        ],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 1
    assert "cannot write (No space left on device)" in out.stderr
    assert "readable up to its last whole record" in out.stderr


def test_decode_reads_a_truncated_recording_up_to_its_last_whole_record(tmp_path):
    f = tmp_path / "run.msgpack"
    recs = [
        {"pipe": "command", "t_rx": 1.0 + i, "frame": wire.to_json_dict(command(seq=i))}
        for i in range(3)
    ]
    data = b"".join(wire.pack_map(r) for r in recs)
    f.write_bytes(data[:-10])
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "decode", str(f)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0
    assert [json.loads(x)["frame"]["seq"] for x in out.stdout.splitlines()] == [0, 1]
    assert "trailing byte(s) of an incomplete frame" in out.stderr


@pytest.mark.parametrize("pipe", ["beam", "actuator", "setpoint"])
def test_replay_refuses_the_pipes_a_replay_would_forge(pipe, capsys):
    """A replayed beam permit or applied current would be a forgery: replay offers neither."""
    from fusion_svc.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["replay", "rec.msgpack", "--pipe", pipe])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err
