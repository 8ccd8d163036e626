"""Recording, replay, export, and the people's views of the pipes (``tap``, ``decode``).

A recording (``run.msgpack``; read back by :mod:`fusion_svc.recording`) is a stream of msgpack
maps, one per record::

    {"pipe": "track.xbox360" | "track.kinect_v2" | "command" | "world",
     "t_rx": monotonic s when the recorder saw it, "frame": {the frame's map}}

Frames come from the taps (so recording never takes a frame from a real reader); ``world``
records are samples of the simulated testbed's true state. The file is flushed after every
batch, so a crash loses at most the last fraction of a second.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import select
import sys
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, BinaryIO

from .cliargs import add_common
from .config import SENSORS, load_config
from .errors import ConfigError, FrameError
from .pipes import FifoWriter, TapReader, pipe_path, tap_path
from .recording import iter_chunks, read_recording
from .sim.world import WorldReader, world_path
from .wire import FrameDecoder, from_map, pack_map

__all__ = ["PIPES", "Recorder", "add_arguments", "run"]

log = logging.getLogger(__name__)

#: the pipes of the set
PIPES = tuple(f"track.{s}" for s in SENSORS) + ("command", "beam", "actuator")


class Recorder:
    """Records every frame seen on the taps (and the sim world state) to a file.

    Parameters
    ----------
    fifo_dir : pipe directory
    out : file to append to
    world : also sample the sim world state (true depth, currents) on every change
    group : pipe group (taps created ``0660``), as ``[pipes] group`` in the config
    """

    def __init__(
        self, fifo_dir: str | Path, out: str | Path, *, world: bool = True, group: str | None = None
    ) -> None:
        self.taps = [TapReader(tap_path(fifo_dir, p), group=group) for p in PIPES]
        self.world = WorldReader(world_path(fifo_dir)) if world else None
        self._last_world_t: float | None = None
        self.path = Path(out)
        self._f: BinaryIO = open(self.path, "ab")
        self.records = {p: 0 for p in PIPES + ("world",)}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def poll(self, timeout: float = 0.02) -> int:
        """Wait up to ``timeout`` for tap data, write what arrived; returns records written."""
        ready, _, _ = select.select(self.taps, [], [], timeout)
        now = time.monotonic()
        n = 0
        for tap in ready:
            for frame in tap.read():
                self._f.write(pack_map({"pipe": tap.name, "t_rx": now, "frame": frame}))
                self.records[tap.name] += 1
                n += 1
        if self.world is not None:
            w = self.world.read()
            if w is not None and w.t != self._last_world_t:
                self._last_world_t = w.t
                self._f.write(pack_map({"pipe": "world", "t_rx": now, "frame": asdict(w)}))
                self.records["world"] += 1
                n += 1
        if n:
            self._f.flush()
        return n

    @property
    def bad_lines(self) -> int:
        return sum(t.bad_lines for t in self.taps)

    def start(self) -> Recorder:
        """Record in a background thread until :meth:`stop`."""

        def loop() -> None:
            while not self._stop.is_set():
                self.poll(0.02)

        self._thread = threading.Thread(target=loop, name="recorder", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.poll(0.0)
        self.close()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
        for t in self.taps:
            t.close()
        if self.world is not None:
            self.world.close()


# ---------------------------------------------------------------- commands


def add_arguments(p: argparse.ArgumentParser, name: str) -> None:
    if name == "tap":
        add_common(p)
        p.add_argument("pipe", choices=PIPES, help="pipe to watch")
        p.add_argument("--count", type=int, default=0, help="stop after N frames (0: never)")
        p.add_argument("--duration", type=float, default=None, metavar="S")
    elif name == "decode":
        p.add_argument("file", help="msgpack stream: a recording, a dump of a pipe, or - (stdin)")
        p.add_argument("-v", "--verbose", action="store_true")
    elif name == "record":
        add_common(p)
        p.add_argument("--out", required=True, help="recording file (appended to)")
        p.add_argument("--duration", type=float, default=None, metavar="S")
        p.add_argument("--no-world", action="store_true", help="do not sample the sim world")
    elif name == "replay":
        add_common(p)
        p.add_argument("file", help="recording to replay")
        p.add_argument(
            "--pipe",
            action="append",
            default=[],
            choices=PIPES,
            help="replay only these pipes (default: the track pipes)",
        )
        p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    elif name == "export":
        p.add_argument("file", help="recording to export")
        p.add_argument("--out", required=True, help="directory for one CSV per pipe")
        p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(_record_cmd=name)


def run(args: argparse.Namespace) -> int:
    return {
        "tap": _tap,
        "decode": _decode,
        "record": _record,
        "replay": _replay,
        "export": _export,
    }[args._record_cmd](args)


def _tap(args: argparse.Namespace) -> int:
    from .proc import Lifecycle

    life = Lifecycle(watch_parent=False)
    tap = TapReader(
        tap_path(args.fifo_dir, args.pipe), group=load_config(args.config).pipes.group or None
    )
    end = time.monotonic() + args.duration if args.duration else math.inf
    n = 0
    try:
        while not life.should_stop() and time.monotonic() < end:
            select.select([tap], [], [], 0.2)
            for obj in tap.read():
                sys.stdout.write(json.dumps(obj) + "\n")
                n += 1
                if args.count and n >= args.count:
                    return 0
            sys.stdout.flush()
    except BrokenPipeError:
        pass
    finally:
        tap.close()
    return 0


def _decode(args: argparse.Namespace) -> int:
    dec = FrameDecoder(max_frame=1 << 16, max_buffer=1 << 20)
    src = sys.stdin.buffer if args.file == "-" else None
    if src is None:
        try:
            src = open(args.file, "rb")
        except OSError as exc:
            raise ConfigError(f"decode: cannot open {args.file} ({exc.strerror})") from None
    n = 0
    try:
        for chunk in iter_chunks(src):
            dec.feed(chunk)
            for obj in dec.iter_maps():
                sys.stdout.write(json.dumps(obj, default=repr) + "\n")
                n += 1
    except BrokenPipeError:
        return 0
    if dec.garbage_bytes or dec.rejected or dec.pending:
        log.warning(
            "decode: %d map(s); skipped %d garbage byte(s), %d non-map object(s), "
            "%d trailing byte(s) of an incomplete frame",
            n,
            dec.garbage_bytes,
            dec.rejected,
            dec.pending,
        )
    return 0


def _record(args: argparse.Namespace) -> int:
    from .proc import Lifecycle

    life = Lifecycle(watch_parent=False)
    rec = Recorder(
        args.fifo_dir,
        args.out,
        world=not args.no_world,
        group=load_config(args.config).pipes.group or None,
    )
    end = time.monotonic() + args.duration if args.duration else math.inf
    next_note = time.monotonic() + 5.0
    try:
        while not life.should_stop() and time.monotonic() < end:
            rec.poll(0.05)
            if time.monotonic() >= next_note:
                log.info("recorded %s", rec.records)
                next_note += 5.0
    finally:
        rec.close()
    log.info("recorded %s to %s", rec.records, rec.path)
    return 0


def _replay(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise ConfigError(f"replay: --speed expected > 0, found {args.speed}")
    records, _ = read_recording(args.file)
    pipes = set(args.pipe or [p for p in PIPES if p.startswith("track.")])
    chosen = [r for r in records if r.get("pipe") in pipes]
    if not chosen:
        raise ConfigError(f"replay: {args.file} has no records for {sorted(pipes)}")
    group = load_config(args.config).pipes.group or None
    writers = {p: FifoWriter(pipe_path(args.fifo_dir, p), group=group) for p in pipes}
    t0_rec, t0 = chosen[0]["t_rx"], time.monotonic()
    sent = bad = 0
    next_note = t0 + 5.0
    for r in chosen:
        delay = t0 + (r["t_rx"] - t0_rec) / args.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        try:
            frame = from_map(r["frame"])
        except FrameError as exc:
            bad += 1
            log.warning("replay: skipping a bad record: %s", exc)
            continue
        # re-stamp to now: a live central judges a track's age by its capture time, and each
        # replay is a new writer with its own seq
        w = writers[r["pipe"]]
        shift = time.monotonic() - r["t_rx"]
        frame = replace(
            frame, seq=w.next_seq, t_send=frame.t_send + shift, t_capture=frame.t_capture + shift
        )
        sent += w.send(frame)
        if time.monotonic() >= next_note:
            log.info("replay: %d/%d frame(s) sent", sent, len(chosen))
            next_note += 5.0
    for w in writers.values():
        w.close()
    log.info("replayed %d frame(s) (%d bad, %d not delivered)", sent, bad, len(chosen) - sent - bad)
    return 0


def _flatten(prefix: str, v: Any, out: dict[str, Any]) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(f"{prefix}.{k}" if prefix else k, x, out)
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _flatten(f"{prefix}[{i}]", x, out)
    else:
        out[prefix] = v


def _export(args: argparse.Namespace) -> int:
    records, dec = read_recording(args.file)
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    by_pipe: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        row = {"t_rx": r.get("t_rx")}
        _flatten("", r.get("frame", {}), row)
        by_pipe.setdefault(str(r.get("pipe")), []).append(row)
    for pipe, rows in by_pipe.items():
        cols = list(dict.fromkeys(k for row in rows for k in row))
        with open(outdir / f"{pipe}.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            w.writerows(rows)
        print(f"{outdir / (pipe + '.csv')}: {len(rows)} rows")
    if dec.garbage_bytes:
        log.warning("export: skipped %d garbage byte(s) in %s", dec.garbage_bytes, args.file)
    return 0
