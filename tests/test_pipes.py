import json
import os
import stat
import subprocess
import sys
import time

import pytest

from fusion_svc import pipes
from fusion_svc.errors import PipeError
from fusion_svc.pipes import FifoReader, FifoWriter, TapReader
from tests.test_wire import track


def test_created_0600_and_checked(fifo_dir):
    p = pipes.ensure_fifo(fifo_dir / "track.xbox360")
    st = os.lstat(p)
    assert stat.S_ISFIFO(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o600


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda p: p.write_text("x"), "expected a FIFO, found a regular file"),
        (lambda p: os.symlink("/tmp", p), "is a symlink"),
        (lambda p: (os.mkfifo(p), os.chmod(p, 0o622)), "writable by others"),
    ],
    ids=["regular-file", "symlink", "other-writable"],
)
def test_unsafe_paths_refused(fifo_dir, make, match):
    p = fifo_dir / "command"
    make(p)
    with pytest.raises(PipeError, match=match):
        FifoReader(p)


def test_foreign_owner_refused(fifo_dir):
    if os.geteuid() != 0:
        pytest.skip("needs root to chown a FIFO to another user")
    p = fifo_dir / "command"
    os.mkfifo(p, 0o600)
    os.chown(p, 12345, -1)
    with pytest.raises(PipeError, match="owned by uid 12345"):
        FifoWriter(p)


def test_writer_without_reader_does_not_block_and_counts(fifo_dir):
    w = FifoWriter(fifo_dir / "track.xbox360")
    t0 = time.monotonic()
    for _ in range(100):
        assert w.send(track(seq=w.next_seq)) is False
    assert time.monotonic() - t0 < 1.0
    assert w.unconnected == 100 and w.sent == 0 and w.next_seq == 0


def test_full_pipe_drops_and_counts_reader_keeps_fresh(fifo_dir):
    r = FifoReader(fifo_dir / "track.xbox360")
    w = FifoWriter(fifo_dir / "track.xbox360")
    for _ in range(200):
        w.send(track(seq=w.next_seq))
    assert w.dropped > 0 and w.sent + w.dropped == 200
    assert w.sent * len(pipes.wire.encode(track())) <= 2 * pipes.PIPE_CAPACITY
    frames = r.read()
    assert len(frames) == w.sent and [f.seq for f in frames] == list(range(w.sent))
    r.close(), w.close()


def test_reader_never_sees_eof_when_writer_dies(fifo_dir):
    path = fifo_dir / "track.kinect_v2"
    r = FifoReader(path)
    code = (
        "import sys; from fusion_svc.pipes import FifoWriter; from tests.test_wire import "
        "track; w = FifoWriter(sys.argv[1]); print(w.send(track(seq=0)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=os.getcwd(),
    )
    assert out.stdout.strip() == "True"
    assert [f.seq for f in r.read()] == [0]
    # the writer is gone: reading again is "nothing yet", not EOF, and does not spin
    assert r.read() == []
    w2 = FifoWriter(path)
    assert w2.send(track(seq=5))
    assert [f.seq for f in r.read()] == [5]


def test_writer_reconnects_after_reader_restart(fifo_dir):
    path = fifo_dir / "command"
    w = FifoWriter(path)
    r = FifoReader(path)
    assert w.send(track(seq=w.next_seq))
    r.close()
    assert w.send(track(seq=w.next_seq)) is False  # EPIPE: reader gone
    r2 = FifoReader(path)
    assert w.send(track(seq=w.next_seq))
    assert [f.seq for f in r2.read()] == [1]


def test_tap_gets_json_and_does_not_steal(fifo_dir):
    path = fifo_dir / "track.kinect_v2"
    r = FifoReader(path)
    w = FifoWriter(path)
    tap = TapReader(fifo_dir / "tap" / "track.kinect_v2")
    for _ in range(3):
        w.send(track(seq=w.next_seq, sensor="kinect_v2"))
    assert [f.seq for f in r.read()] == [0, 1, 2]
    lines = tap.read()
    assert [m["seq"] for m in lines] == [0, 1, 2] and lines[0]["sensor"] == "kinect_v2"
    assert r.seq_gaps == 0


def test_cat_on_tap_sees_json_lines(fifo_dir):
    path = fifo_dir / "track.kinect_v2"
    r = FifoReader(path)
    w = FifoWriter(path)
    cat = subprocess.Popen(
        ["cat", str(fifo_dir / "tap" / "track.kinect_v2")], stdout=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 5
        while w.tap.lines == 0 and time.monotonic() < deadline:
            w.send(track(seq=w.next_seq))
            time.sleep(0.01)
        w.close()  # EOF for cat
        out = cat.communicate(timeout=5)[0].decode().splitlines()
    finally:
        if cat.poll() is None:
            cat.kill()
            cat.wait()
    assert out and json.loads(out[0])["type"] == "track"
    assert len(r.read()) == w.sent


def test_seq_gap_logged_once_with_hint(fifo_dir, caplog):
    path = fifo_dir / "track.xbox360"
    r = FifoReader(path)
    w = FifoWriter(path)
    for seq in (0, 1, 5, 9):
        w.send(track(seq=seq))
    with caplog.at_level("WARNING"):
        r.read()
    assert r.seq_gaps == 6
    msgs = [m for m in caplog.messages if "never arrived" in m]
    assert len(msgs) == 1 and "tap" in msgs[0]


def test_garbage_on_pipe_counted_frames_survive(fifo_dir):
    path = fifo_dir / "command"
    r = FifoReader(path)
    fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    os.write(fd, b"\xffnot a frame\x00")
    os.close(fd)
    w = FifoWriter(path)
    w.send(track(seq=0))
    assert [f.seq for f in r.read()] == [0]
    assert r.decoder.garbage_bytes > 0


def test_group_pipes_are_0660(fifo_dir):
    import grp

    group = grp.getgrgid(os.getegid()).gr_name
    p = pipes.ensure_fifo(fifo_dir / "g" / "command", group=group)
    assert stat.S_IMODE(os.lstat(p).st_mode) == 0o660
    assert stat.S_IMODE(os.lstat(p.parent).st_mode) == 0o750
    with pytest.raises(PipeError, match="no such group"):
        pipes.ensure_fifo(fifo_dir / "h" / "command", group="no-such-group-xyz")


def test_bad_frames_logged_rate_limited(fifo_dir, caplog):
    path = fifo_dir / "command"
    r = FifoReader(path)
    with caplog.at_level("WARNING"):
        for _ in range(5):
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
            os.write(fd, b"\x00garbage")
            os.close(fd)
            r.read()
    assert r.decoder.garbage_bytes == 40
    assert len([m for m in caplog.messages if "garbage byte" in m]) == 1


def test_a_drain_larger_than_the_decoder_buffer_loses_nothing(fifo_dir):
    import fcntl

    path = fifo_dir / "track.xbox360"
    r = FifoReader(path)
    frames = b"".join(pipes.wire.encode(track(seq=i)) for i in range(200))
    assert len(frames) > r.decoder.max_buffer
    fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    try:  # a pipe whose shrink failed: it holds 64 KiB
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), 65536)
        for i in range(0, len(frames), 4096):
            os.write(fd, frames[i : i + 4096])
    finally:
        os.close(fd)
    assert [f.seq for f in r.read()] == list(range(200))
    assert r.decoder.garbage_bytes == 0 and r.decoder.pending == 0 and r.seq_gaps == 0
    r.close()


def test_a_tap_swapped_for_a_symlink_is_never_written_through(fifo_dir):
    """A tap replaced by a symlink to a regular file had that file overwritten with JSON
    lines; now the open is O_NOFOLLOW and checked by fstat: the tap is skipped, counted, and
    the real pipe carries on."""
    r = FifoReader(fifo_dir / "track.kinect_v2")
    w = FifoWriter(fifo_dir / "track.kinect_v2")
    victim = fifo_dir / "victim.txt"
    victim.write_text("keep me\n")
    tap = fifo_dir / "tap" / "track.kinect_v2"
    tap.unlink()
    tap.symlink_to(victim)
    try:
        assert w.send(track())
        assert victim.read_text() == "keep me\n"
        assert w.tap.refused == 1
        assert len(r.read()) == 1  # the real pipe still works
    finally:
        w.close()
        r.close()


@pytest.mark.parametrize("swap", ["regular-file", "symlink"])
def test_a_pipe_swapped_after_its_check_is_refused_on_reopen(fifo_dir, swap):
    """A writer (re)opens its pipe later than its first check: a FIFO swapped for a regular
    file, or for a symlink to one, is refused then (fstat of the opened descriptor /
    O_NOFOLLOW) instead of being written into."""
    w = FifoWriter(fifo_dir / "command", tap=False)  # no reader yet: opened on first send
    p = fifo_dir / "command"
    victim = fifo_dir / "victim.txt"
    victim.write_text("keep me\n")
    p.unlink()
    if swap == "regular-file":
        p.write_text("keep me too\n")
    else:
        p.symlink_to(victim)
    try:
        with pytest.raises(PipeError, match="symlink|expected a FIFO"):
            w.send(track())
        assert victim.read_text() == "keep me\n"
        if swap == "regular-file":
            assert p.read_text() == "keep me too\n"
    finally:
        w.close()


def test_a_status_file_is_never_written_through_a_planted_link(tmp_path):
    """The status file's temporary was opened with open(tmp, "w"), following a symlink
    planted at its name; now it is created O_EXCL | O_NOFOLLOW (a stale one unlinked)."""
    from fusion_svc.status import StatusWriter, read_status

    s = StatusWriter(tmp_path, "central")
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    (s.dir / "central.json.tmp").symlink_to(victim)
    assert s.update(100.0, state="track")
    assert victim.read_text() == "keep me\n"
    assert read_status(tmp_path)["central"]["state"] == "track"


def test_a_group_writable_pipe_directory_needs_pipes_group(tmp_path):
    """A pipe directory writable by its group lets that group's members plant pipes: refused
    unless pipes.group names that very group (fails with the group rule removed)."""
    import grp

    d = tmp_path / "fifo"
    d.mkdir(mode=0o700)
    os.chmod(d, 0o770)
    with pytest.raises(PipeError, match=r"writable by its group .*pipes.group is not set"):
        pipes.ensure_dir(d)
    own = grp.getgrgid(os.stat(d).st_gid).gr_name
    assert pipes.ensure_dir(d, group=own) == d  # the configured group: shared on purpose
    other = next((g.gr_name for g in grp.getgrall() if g.gr_gid != os.stat(d).st_gid), None)
    if other is not None:
        with pytest.raises(PipeError, match=rf"its group is not '{other}'"):
            pipes.ensure_dir(d, group=other)
    os.chmod(d, 0o750)  # group may read and traverse, not write: fine without a group
    assert pipes.ensure_dir(d) == d
