"""Recording, replay, and the people's views of the pipes (``tap``, ``decode``).

A recording (``run.msgpack``; read back by :mod:`fusion_svc.recording`) is a stream of msgpack
maps, one per record::

    {"pipe": "track.xbox360" | "track.kinect_v2" | "command" | ... | "world" | "status",
     "t_rx": monotonic s when the recorder saw it, "frame": {the frame's map}}

Frames come from the taps of :data:`PIPES` (so recording never takes a frame from a real
reader); ``world`` records are samples of the simulated testbed's true state; ``status``
records are the processes' status files, each time one changed (at most every
``status_period_s``): ``{"name": process, "doc": the file's JSON text, "cpu_percent": %,
"rss_mb": MiB}`` (CPU and memory measured by the recorder with psutil; None on a process's
first sample), so that a report from any recording has the process figures too.

Each batch of records goes to the file in whole ``write()`` calls, unbuffered, so a crash
loses at most the batch being written. A write that fails (disk full, I/O error) stops the
recording with a message (:attr:`Recorder.failed`); the file is readable up to its last whole
record, and a recorder appending to it later first cuts off the incomplete record at its end.
The taps are opened ``O_RDWR``, so a writer that restarts does not end the recording.

``export`` (CSV, MATLAB, Parquet) is :mod:`fusion_svc.export`; ``report`` is
:mod:`fusion_svc.report_cmd`.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import select
import sys
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from .cliargs import add_common
from .config import SENSORS, load_config
from .errors import EXIT_FAILURE, ConfigError, FrameError
from .pipes import FifoWriter, TapReader, pipe_path, tap_path
from .recording import cut_incomplete_tail, iter_chunks, read_recording
from .sim.world import WorldReader, world_path
from .status import status_dir
from .status_sample import StatusSampler
from .wire import FrameDecoder, from_map, pack_map

__all__ = [
    "PIPES",
    "REPLAYABLE",
    "RECORD_KINDS",
    "Recorder",
    "check_set_dir",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

#: the pipes of the set, recorded from their taps (add a pipe here and it is recorded; the
#: readers of a recording skip, with a count, what they do not know)
PIPES: tuple[str, ...] = tuple(f"track.{s}" for s in SENSORS) + (
    "command",
    "setpoint",
    "beam",
    "actuator",
)
#: the pipes ``replay`` may write: the inputs of central and of the actuator. Never ``beam``
#: (a replay would forge beam permits), ``actuator`` (it would fake what the valves apply)
#: or ``setpoint`` (an operator's request is meant for its moment)
REPLAYABLE: tuple[str, ...] = tuple(f"track.{s}" for s in SENSORS) + ("command",)
#: every record kind a recording holds: the pipes, then the sim truth and the status samples
RECORD_KINDS: tuple[str, ...] = PIPES + ("world", "status")


class Recorder:
    """Records every frame seen on the taps (and the sim world state, and the status files).

    Parameters
    ----------
    fifo_dir : pipe directory
    out : file to append to
    world : also sample the sim world state (true depth, currents) on every change
    status : also record each status file when it changed, at most every ``status_period_s``
    group : pipe group (taps created ``0660``), as ``[pipes] group`` in the config

    Attributes
    ----------
    records : {kind: records written}
    failed : None, or why the recording stopped (a write failed: disk full, I/O error)
    """

    def __init__(
        self,
        fifo_dir: str | Path,
        out: str | Path,
        *,
        world: bool = True,
        status: bool = True,
        status_period_s: float = 1.0,
        group: str | None = None,
    ) -> None:
        self.taps = [TapReader(tap_path(fifo_dir, p), group=group) for p in PIPES]
        self.world = WorldReader(world_path(fifo_dir)) if world else None
        self.status = StatusSampler(fifo_dir, period_s=status_period_s) if status else None
        self._last_world_t: float | None = None
        self.path = Path(out)
        cut_incomplete_tail(self.path)
        self._f = open(self.path, "ab", buffering=0)
        self.records = {p: 0 for p in RECORD_KINDS}
        self.bytes_written = 0
        self.failed: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _write(self, batch: list[dict[str, Any]]) -> None:
        """Write a batch of records in whole ``write()`` calls; on failure stop recording."""
        if self.failed is not None or not batch:
            return
        view = memoryview(b"".join(pack_map(r) for r in batch))
        try:
            while view:
                n = self._f.write(view)
                self.bytes_written += n
                view = view[n:]
        except OSError as exc:
            self.failed = (
                f"recording {self.path}: cannot write ({exc.strerror or exc}) after "
                f"{self.bytes_written} byte(s): recording stopped; the file is readable up "
                "to its last whole record"
            )
            log.error("%s", self.failed)
            return
        for r in batch:
            self.records[r["pipe"]] = self.records.get(r["pipe"], 0) + 1

    def poll(self, timeout: float = 0.02, *, force_status: bool = False) -> int:
        """Wait up to ``timeout`` for tap data, write what arrived; returns records written."""
        if self.failed is not None:
            time.sleep(timeout)
            return 0
        ready, _, _ = select.select(self.taps, [], [], timeout)
        now = time.monotonic()
        batch = []
        for tap in ready:
            for frame in tap.read():
                batch.append({"pipe": tap.name, "t_rx": now, "frame": frame})
        if self.world is not None:
            w = self.world.read()
            if w is not None and w.t != self._last_world_t:
                self._last_world_t = w.t
                batch.append({"pipe": "world", "t_rx": now, "frame": asdict(w)})
        if self.status is not None:
            for doc in self.status.sample(now, force=force_status):
                batch.append({"pipe": "status", "t_rx": now, "frame": doc})
        self._write(batch)
        return 0 if self.failed is not None else len(batch)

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
        """Stop the thread, record what is left (and the final status files), close."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.poll(0.0, force_status=True)
        self.close()

    def close(self) -> None:
        if not self._f.closed:
            try:
                self._f.close()
            except OSError as exc:  # nothing is buffered: a failed close loses no record
                log.warning("recording %s: close failed (%s)", self.path, exc)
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
        p.add_argument("--no-status", action="store_true", help="do not record the status files")
    elif name == "replay":
        add_common(p)
        p.add_argument("file", help="recording to replay")
        p.add_argument(
            "--pipe",
            action="append",
            default=[],
            choices=REPLAYABLE,
            help="replay only these pipes (default: the track pipes; never beam, actuator or "
            "setpoint: a replayed permit or applied current would be a forgery)",
        )
        p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    p.set_defaults(_record_cmd=name)


def run(args: argparse.Namespace) -> int:
    return {
        "tap": _tap,
        "decode": _decode,
        "record": _record,
        "replay": _replay,
    }[args._record_cmd](args)


def check_set_dir(fifo_dir: str | Path, pipe: str) -> None:
    """Refuse a pipe directory where no set runs (no such directory, no pipe ``pipe``, or no
    status files), with a hint where to look; never creates anything. Raises ConfigError."""
    d = Path(fifo_dir)
    if not d.is_dir():
        problem = f"no pipe directory {d}"
    elif not pipe_path(d, pipe).exists():
        problem = f"no set runs in {d}: it has no pipe {pipe!r}"
    elif not any(status_dir(d).glob("*.json")):
        problem = f"no set runs in {d}: it has no status files ({status_dir(d)}/*.json)"
    else:
        return
    raise ConfigError(f"{problem}; {_where_hint(d)}")


def _where_hint(given: Path) -> str:
    """Where a set was last seen: candidate pipe directories holding status files."""
    env = os.environ.get("FUSION_SVC_FIFO_DIR")
    seen = []
    for cand in dict.fromkeys(c for c in (env, "fifo", "/run/fusion-svc") if c):
        c = Path(cand)
        if c.resolve() == given.resolve():
            continue
        try:
            files = list(status_dir(c).glob("*.json")) if c.is_dir() else []
            newest = max((f.stat().st_mtime for f in files), default=None)
        except OSError:  # unreadable, or a file gone meanwhile: no hint from it
            continue
        if newest is not None:
            seen.append(
                f"{c} (status files, newest {time.strftime('%F %T', time.localtime(newest))})"
            )
    parts = []
    if env:
        parts.append(f"$FUSION_SVC_FIFO_DIR is {env}")
    if seen:
        parts.append("a set was last seen in " + ", ".join(seen))
    parts.append("pass the --fifo-dir the set was started with (`fusion-svc up --fifo-dir DIR`)")
    return "; ".join(parts)


def _tap(args: argparse.Namespace) -> int:
    from .proc import Lifecycle

    group = load_config(args.config).pipes.group or None
    check_set_dir(args.fifo_dir, args.pipe)
    life = Lifecycle(watch_parent=False)
    tap = TapReader(tap_path(args.fifo_dir, args.pipe), group=group)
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
        status=not args.no_status,
        group=load_config(args.config).pipes.group or None,
    )
    end = time.monotonic() + args.duration if args.duration else math.inf
    next_note = time.monotonic() + 5.0
    try:
        while not life.should_stop() and time.monotonic() < end and rec.failed is None:
            rec.poll(0.05)
            if time.monotonic() >= next_note:
                log.info("recorded %s", rec.records)
                next_note += 5.0
        if rec.failed is None:
            rec.poll(0.0, force_status=True)
    finally:
        rec.close()
    log.info("recorded %s to %s (%d bytes)", rec.records, rec.path, rec.bytes_written)
    return EXIT_FAILURE if rec.failed is not None else 0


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
