"""``fusion-svc bench ipc --json OUT``: is a FIFO with msgpack frames the right transport?

One-way latency and throughput of track-sized frames (a :class:`~fusion_svc.wire.TrackFrame`
as the tracker sends it, ≈ 300 bytes of msgpack) between two processes, four transports side
by side in one run:

- ``fifo_msgpack``: the production path, :class:`~fusion_svc.pipes.FifoWriter` (non-blocking,
  shrunk pipe, tap) → :class:`~fusion_svc.pipes.FifoReader` (``select`` then drain, decode and
  validate);
- ``mp_queue``: ``multiprocessing.Queue`` of the encoded bytes;
- ``unix_dgram``: a Unix datagram socket (``AF_UNIX``/``SOCK_DGRAM``), one frame per datagram;
- ``zmq_ipc``: ZeroMQ ``PUSH``/``PULL`` over ``ipc://`` (pyzmq; ``null`` with the reason when
  pyzmq is not installed).

Every receiver decodes and validates with the same :class:`~fusion_svc.wire.FrameDecoder`.
Latency: ``--frames`` frames paced at ``--rate`` Hz, each stamped (``t_send``,
``time.monotonic()``) just before it is sent; latency = receive time − ``t_send``. Throughput:
``--burst`` frames sent back to back; ``msgs_per_s`` = frames received / time from the first to
the last received; ``dropped`` (burst) and ``paced_dropped`` (latency phase) = frames the sender
could not hand over without blocking (the FIFO drops a frame on a full pipe by design, which a
receiver stalled for a few frames' time on a loaded machine meets even at a paced rate; the
others queue or block).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import select
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import wire
from ..pipes import FifoReader, FifoWriter
from .common import machine, positive, write_json

__all__ = ["add_arguments", "run", "VARIANTS", "bench_variant", "track_sample"]

VARIANTS = ("fifo_msgpack", "mp_queue", "unix_dgram", "zmq_ipc")
_IDLE_S = 0.5  # a receiver that saw nothing for this long takes the sender to be done


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--frames", type=positive(int), default=2000, help="latency frames (2000)")
    p.add_argument("--rate", type=positive(float), default=500.0, help="their rate, Hz (500)")
    p.add_argument("--burst", type=positive(int), default=20000, help="throughput frames")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated transports")


def track_sample(seq: int, t_send: float) -> wire.TrackFrame:
    """A track frame as the tracker sends it while tracking."""
    return wire.TrackFrame(
        src="tracker.kinect_v2",
        seq=seq,
        t_send=t_send,
        sensor="kinect_v2",
        t_capture=t_send - 0.0065,
        x=(701.234567, -0.1234567),
        P=((3.2109876, 0.51234), (0.51234, 45.678901)),
        z=702.345678,
        R=60.0,
        K=(0.0512345, 0.0712345),
        state="tracking",
        face=(812, 344, 291, 291),
        fps=29.97,
        detector="cpu",
    )


# --------------------------------------------------------------- transports (send, receive)
# Each sender is (setup() -> send(bytes_or_frame) -> bool, close()); each receiver yields the
# decoded frames available within a timeout.


class _Fifo:
    def __init__(self, d: Path) -> None:
        self.path = d / "track.bench"
        self.reader: FifoReader | None = None

    def open_receiver(self) -> None:
        self.reader = FifoReader(self.path)

    def receive(self, timeout: float) -> list[wire.Frame]:
        r, _, _ = select.select([self.reader], [], [], timeout)
        return self.reader.read() if r else []

    def open_sender(self) -> Callable[[wire.TrackFrame], bool]:
        w = FifoWriter(self.path)
        return w.send

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()


class _Queue:
    def __init__(self, d: Path) -> None:
        self.q: Any = mp.get_context("fork").Queue(maxsize=0)
        self.dec = wire.FrameDecoder()

    def open_receiver(self) -> None:
        pass

    def receive(self, timeout: float) -> list[wire.Frame]:
        import queue

        try:
            self.dec.feed(self.q.get(timeout=timeout))
        except queue.Empty:
            return []
        return list(self.dec.iter_frames())

    def open_sender(self) -> Callable[[wire.TrackFrame], bool]:
        def send(f: wire.TrackFrame) -> bool:
            self.q.put(wire.encode(f))
            return True

        return send

    def close(self) -> None:
        self.q.close()


class _Dgram:
    def __init__(self, d: Path) -> None:
        self.path = str(d / "dgram.sock")
        self.sock: socket.socket | None = None
        self.dec = wire.FrameDecoder()

    def open_receiver(self) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.setblocking(False)

    def receive(self, timeout: float) -> list[wire.Frame]:
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return []
        while True:
            try:
                self.dec.feed(self.sock.recv(65536))
            except BlockingIOError:
                break
        return list(self.dec.iter_frames())

    def open_sender(self) -> Callable[[wire.TrackFrame], bool]:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.connect(self.path)
        s.setblocking(False)

        def send(f: wire.TrackFrame) -> bool:
            try:
                s.send(wire.encode(f))
            except BlockingIOError:
                return False
            return True

        return send

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()


class _Zmq:
    def __init__(self, d: Path) -> None:
        import zmq  # noqa: F401 - refuse early when absent

        self.addr = f"ipc://{d / 'zmq.sock'}"
        self.sock: Any = None
        self.dec = wire.FrameDecoder()

    def open_receiver(self) -> None:
        import zmq

        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.PULL)
        self.sock.bind(self.addr)

    def receive(self, timeout: float) -> list[wire.Frame]:
        import zmq

        if not self.sock.poll(int(timeout * 1000)):
            return []
        while True:
            try:
                self.dec.feed(self.sock.recv(zmq.NOBLOCK))
            except zmq.Again:
                break
        return list(self.dec.iter_frames())

    def open_sender(self) -> Callable[[wire.TrackFrame], bool]:
        import zmq

        ctx = zmq.Context()
        s = ctx.socket(zmq.PUSH)
        s.connect(self.addr)
        time.sleep(0.2)  # let the connection come up before the first frame

        def send(f: wire.TrackFrame) -> bool:
            try:
                s.send(wire.encode(f), zmq.NOBLOCK)
            except zmq.Again:
                return False
            return True

        return send

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close(linger=0)
            self.ctx.term()


_TRANSPORTS = {"fifo_msgpack": _Fifo, "mp_queue": _Queue, "unix_dgram": _Dgram, "zmq_ipc": _Zmq}


def _sender(t: Any, n: int, rate_hz: float, burst: int, out: Any) -> None:
    send = t.open_sender()
    time.sleep(0.3)  # the receiver is listening
    period, t_next = 1.0 / rate_hz, time.monotonic()
    paced_dropped = 0
    for k in range(n):
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
        paced_dropped += not send(track_sample(k, time.monotonic()))
    time.sleep(2 * _IDLE_S)  # the receiver's end of the latency phase
    dropped = 0
    for k in range(burst):
        dropped += not send(track_sample(n + k, time.monotonic()))
    out.put((paced_dropped, dropped))


def _collect(t: Any, expect: int) -> list[tuple[float, float]]:
    """(receive time, t_send) of each frame until ``expect`` arrived or the line went idle."""
    got: list[tuple[float, float]] = []
    idle_since = time.monotonic()
    while len(got) < expect:
        frames = t.receive(0.05)
        now = time.monotonic()
        if frames:
            got += [(now, f.t_send) for f in frames]
            idle_since = now
        elif got and now - idle_since > _IDLE_S:
            break
        elif not got and now - idle_since > 10.0:
            break
    return got


def bench_variant(name: str, *, frames: int, rate_hz: float, burst: int) -> dict[str, Any]:
    """One transport: ``{"p50_us", "p99_us", "msgs_per_s", ...}``."""
    with tempfile.TemporaryDirectory(prefix="fusion-svc-ipc-") as d:
        t = _TRANSPORTS[name](Path(d))
        t.open_receiver()
        out = mp.get_context("fork").Queue()
        child = mp.get_context("fork").Process(
            target=_sender, args=(t, frames, rate_hz, burst, out), daemon=True
        )
        child.start()
        try:
            lat = _collect(t, frames)
            thr = _collect(t, burst)
            paced_dropped, dropped = out.get(timeout=30)
        finally:
            child.join(timeout=10)
            if child.is_alive():
                child.kill()
            t.close()
    us = np.array([(r - s) * 1e6 for r, s in lat])
    span = thr[-1][0] - thr[0][0] if len(thr) > 1 else float("nan")
    return {
        "p50_us": round(float(np.median(us)), 1) if us.size else None,
        "p99_us": round(float(np.percentile(us, 99)), 1) if us.size else None,
        "msgs_per_s": round((len(thr) - 1) / span) if span > 0 else None,
        "received": len(lat),
        "paced_dropped": int(paced_dropped),
        "burst_received": len(thr),
        "dropped": int(dropped),
    }


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    names = [v for v in args.variants.split(",") if v]
    for v in names:
        if v not in VARIANTS:
            raise ConfigError(f"--variants: expected names in {VARIANTS}, found {v!r}")
    doc: dict[str, Any] = {}
    for v in names:
        try:
            doc[v] = bench_variant(v, frames=args.frames, rate_hz=args.rate, burst=args.burst)
        except ModuleNotFoundError as exc:  # pyzmq not installed
            doc[v] = None
            doc.setdefault("skipped", {})[v] = f"{exc} (pip install pyzmq)"
        print(f"ipc {v}: {doc[v]}", flush=True)
    doc["frame_bytes"] = len(wire.encode(track_sample(0, time.monotonic())))
    doc["settings"] = {"frames": args.frames, "rate_hz": args.rate, "burst": args.burst}
    doc["machine"] = machine()
    write_json(args.json, doc)
    return 0
