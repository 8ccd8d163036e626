import os
import time

from fusion_svc.sim.world import WorldReader, WorldState, WorldWriter


def test_world_round_trip_between_writer_and_reader(tmp_path):
    path = tmp_path / "sim.world"
    r = WorldReader(path)
    assert r.read() is None  # no writer yet
    w = WorldWriter(path)
    w.write(WorldState(t=1.5, depth_mm=700.0, inlet_mA=100.0))
    assert r.read() == WorldState(t=1.5, depth_mm=700.0, inlet_mA=100.0)
    w.write(WorldState(t=1.6, depth_mm=699.0))
    assert r.read().depth_mm == 699.0
    # a restarted writer keeps the sequence even and readers keep working
    w.close()
    w2 = WorldWriter(path)
    w2.write(WorldState(t=2.0, depth_mm=698.0))
    assert r.read().depth_mm == 698.0


def _hold_odd(path):
    """Leave the file as a writer preempted mid-write leaves it: the counter odd."""
    import mmap
    import struct

    fd = os.open(path, os.O_RDWR)
    mm = mmap.mmap(fd, 0)
    os.close(fd)
    seq = struct.unpack_from("<Q", mm, 8)[0]
    struct.pack_into("<Q", mm, 8, seq + 1)
    return mm, seq


def test_a_read_during_a_stalled_write_returns_the_last_good_state_and_counts_it(tmp_path):
    path = tmp_path / "sim.world"
    w = WorldWriter(path)
    w.write(WorldState(t=1.0, depth_mm=690.0))
    r = WorldReader(path, wait_s=0.01)
    assert r.read().depth_mm == 690.0 and r.failures == 0
    mm, seq = _hold_odd(path)
    t0 = time.monotonic()
    s = r.read()
    assert s == WorldState(t=1.0, depth_mm=690.0)  # the last good one, not a made-up depth
    assert r.failures == 1 and time.monotonic() - t0 >= 0.01
    fresh = WorldReader(path, wait_s=0.0)
    assert fresh.read() is None and fresh.failures == 1  # nothing good yet: nothing at all
    mm.close()
    w.write(WorldState(t=2.0, depth_mm=695.0))
    assert r.read().depth_mm == 695.0 and r.failures == 1


def test_a_read_waits_for_a_writer_that_finishes_within_wait_s(tmp_path):
    import struct
    import threading

    path = tmp_path / "sim.world"
    w = WorldWriter(path)
    w.write(WorldState(t=1.0, depth_mm=690.0))
    r = WorldReader(path, wait_s=1.0)
    mm, seq = _hold_odd(path)

    def finish():
        time.sleep(0.02)
        struct.pack_into("<d", mm, 16 + 8, 680.0)  # depth_mm, then the counter even again
        struct.pack_into("<Q", mm, 8, seq + 2)

    th = threading.Thread(target=finish)
    th.start()
    s = r.read()
    th.join()
    mm.close()
    assert s.depth_mm == 680.0 and r.failures == 0


def _busy_writer(path, stop):
    w = WorldWriter(path)
    i = 1
    while not stop.is_set():
        w.write(WorldState(t=float(i), depth_mm=float(i)))  # t == depth: a torn read shows
        i += 1


def test_a_busy_writer_never_makes_a_reader_see_nothing_or_a_torn_state(tmp_path):
    """Seen twice in loaded CI runs: a read returned None after states had been read. The
    writer's ``struct.pack_into`` cleared the counter before writing it, and a reader in
    between saw 0, "never written" (a few hundred times in 10 s of a busy writer). A writer
    process rewrites the state as fast as it can while this process reads for 2 s."""
    import multiprocessing as mp

    path = tmp_path / "sim.world"
    WorldWriter(path).close()  # the file exists, never written
    stop = mp.Event()
    proc = mp.get_context("fork").Process(target=_busy_writer, args=(path, stop), daemon=True)
    proc.start()
    try:
        r = WorldReader(path)
        end = time.monotonic() + 10.0
        while r.read() is None and time.monotonic() < end:
            pass
        assert r.last is not None, "the writer process never wrote"
        reads = nothing = torn = 0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            s = r.read()
            reads += 1
            nothing += s is None
            torn += s is not None and s.t != s.depth_mm
    finally:
        stop.set()
        proc.join(timeout=10)
    assert reads > 10_000, reads
    assert nothing == 0 and torn == 0, (nothing, torn, reads)
