"""Sanity checks of fusion_svc/bench/ipc.py (loose: the targets are judged in the benchmark)."""

import pytest

from fusion_svc import wire
from fusion_svc.bench import ipc


@pytest.mark.parametrize("variant", ["fifo_msgpack", "mp_queue", "unix_dgram"], ids=str)
def test_each_transport_delivers_and_is_timed(variant):
    r = ipc.bench_variant(variant, frames=100, rate_hz=1000.0, burst=500)
    # Every paced frame the sender handed over arrives. The FIFO drops a frame on a full pipe by
    # design (and counts it), which a receiver stalled on a loaded machine meets: CI saw 9 of 100.
    assert r["received"] + r["paced_dropped"] == 100
    assert r["received"] >= 50
    assert 0 < r["p50_us"] <= r["p99_us"] < 1e6
    assert r["burst_received"] + r["dropped"] >= 500 - 1 and r["msgs_per_s"] > 0


def test_zmq_transport_when_installed():
    pytest.importorskip("zmq")
    r = ipc.bench_variant("zmq_ipc", frames=50, rate_hz=1000.0, burst=200)
    assert r["received"] == 50 and 0 < r["p50_us"] <= r["p99_us"]


def test_the_sample_is_a_valid_track_frame_of_track_size():
    f = ipc.track_sample(3, 100.0)
    data = wire.encode(f)
    dec = wire.FrameDecoder()
    dec.feed(data)
    assert list(dec.iter_frames()) == [f] and 150 < len(data) < wire.MAX_FRAME
