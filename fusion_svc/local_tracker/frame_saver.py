"""``--save-frames DIR``: record the tracker's frames, off the loop's thread.

The recording format is :mod:`.capture_replay`'s (``DIR/index.json`` + one ``.npz`` per frame;
played back with ``--source replay:DIR``). :meth:`FrameSaver.save` only queues the frame; one
background thread compresses and writes; a full queue drops the frame and counts it, so
recording never slows the tracker. The writer thread stops at its first failure (a full disk, a
frame it cannot encode): :attr:`FrameSaver.error` holds it, the frames still queued and all
later ones are dropped and counted, and :meth:`FrameSaver.close` never blocks on a queue nobody
drains.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError
from .capture import RGBDFrame
from .capture_replay import FORMAT, INDEX, INDEX_EVERY_S, VERSION, npz_bytes

__all__ = ["FrameSaver"]

log = logging.getLogger(__name__)


class FrameSaver:
    """Record frames into a directory (see the module notes), off the caller's thread.

    Parameters
    ----------
    directory : created if absent; must not hold a recording already
    sensor : written into the index (the replay checks it)
    max_queue : frames waiting to be written; a full queue drops new frames (counted)
    compresslevel : zlib level, 1 (fast) .. 9
    clock : monotonic time source (index rewrite interval)

    Attributes
    ----------
    saved, dropped : frames written / refused because the writer was behind
    error : the exception that stopped the writer thread, or None
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        *,
        sensor: str | None = None,
        max_queue: int = 8,
        compresslevel: int = 1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.dir = Path(directory)
        if (self.dir / INDEX).exists() or any(self.dir.glob("*.npz")):
            raise ConfigError(
                f"--save-frames: {self.dir} already holds a recording; choose an empty directory"
            )
        if not 1 <= compresslevel <= 9:
            raise ConfigError(
                f"--save-frames: compresslevel expected 1..9, found {compresslevel!r}"
            )
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--save-frames: cannot create {self.dir}: {exc.strerror}") from None
        self.sensor = sensor
        self.compresslevel = compresslevel
        self._clock = clock
        self._q: queue.Queue[tuple[int, RGBDFrame] | None] = queue.Queue(max_queue)
        self._entries: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._next = 0
        self._last_index = clock()
        self.saved = 0
        self.dropped = 0
        self.error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="frame-saver", daemon=True)
        self._thread.start()

    def save(self, frame: RGBDFrame) -> bool:
        """Queue ``frame`` for writing; False if it was dropped (writer behind or stopped)."""
        if self._closed or self.error is not None:
            self.dropped += 1
            return False
        try:
            self._q.put_nowait((self._next, frame))
        except queue.Full:
            self.dropped += 1
            return False
        self._next += 1
        return True

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            k, frame = item
            try:
                self._write(k, frame)
            except Exception as exc:  # noqa: BLE001 — OSError (ENOSPC) or a bad frame: stop
                self.error = exc
                self.dropped += 1  # the frame being written
                log.error(
                    "--save-frames: writing to %s failed, recording stopped: %s: %s",
                    self.dir,
                    type(exc).__name__,
                    exc,
                )
                self._drain()
                return

    def _drain(self) -> None:
        """Drop (and count) what is queued; the writer has stopped."""
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return
            if item is not None:
                self.dropped += 1

    def _write(self, k: int, frame: RGBDFrame) -> None:
        name = f"{k:06d}.npz"
        tmp = self.dir / (name + ".part")
        tmp.write_bytes(npz_bytes(frame, compresslevel=self.compresslevel))
        os.replace(tmp, self.dir / name)
        entry = {
            "file": name,
            "t_capture": float(frame.t_capture),
            "colour_to_depth": [float(v) for v in frame.colour_to_depth],
            "z_mm": frame.z_mm,
            "truth_mm": frame.truth_mm,
        }
        with self._lock:
            self._entries.append(entry)
        self.saved += 1
        now = self._clock()
        if now - self._last_index >= INDEX_EVERY_S:
            self._last_index = now
            self._write_index()

    def _write_index(self) -> None:
        with self._lock:
            doc = {
                "format": FORMAT,
                "version": VERSION,
                "sensor": self.sensor,
                "frames": list(self._entries),
            }
        tmp = self.dir / (INDEX + ".part")
        tmp.write_text(json.dumps(doc, separators=(",", ":")))
        os.replace(tmp, self.dir / INDEX)

    def close(self, *, timeout_s: float = 30.0) -> None:
        """Write what is queued, then the index (idempotent); waits at most ``timeout_s``
        (s) for the writer, and returns at once if it has stopped on an error."""
        if self._closed:
            return
        self._closed = True
        deadline = self._clock() + timeout_s
        while self._thread.is_alive():  # bounded: never block on a queue nobody drains
            try:
                self._q.put(None, timeout=0.1)
                break
            except queue.Full:
                if self._clock() >= deadline:
                    break
        self._thread.join(max(0.0, deadline - self._clock()))
        if not self._thread.is_alive():
            self._drain()  # frames queued after the writer stopped
        if self._thread.is_alive():
            log.error("--save-frames: the writer did not finish within %.0f s", timeout_s)
        if self._entries or self.error is None:
            try:
                self._write_index()
            except OSError as exc:
                log.error("--save-frames: cannot write %s: %s", self.dir / INDEX, exc)
        log.info(
            "--save-frames: %d frames saved to %s, %d dropped", self.saved, self.dir, self.dropped
        )

    def __enter__(self) -> FrameSaver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
