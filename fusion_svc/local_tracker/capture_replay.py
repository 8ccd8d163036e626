"""``--source replay:PATH`` and ``--save-frames DIR``: the project's own RGB-D recordings.

A recording is a directory::

    DIR/index.json       {"format": "fusion-svc-rgbd", "version": 1, "sensor": "xbox360",
                          "frames": [{"file": "000000.npz", "t_capture": 12.345,
                                      "colour_to_depth": [sx, sy, ox, oy],
                                      "z_mm": null, "truth_mm": 700.0}, ...]}
    DIR/000000.npz ...   one compressed numpy archive per frame: ``colour`` ((H, W, 3) uint8
                          BGR), ``depth_mm`` ((h, w) uint16 mm, 0 = invalid), ``t_capture``
                          (float64 s); an array is absent where the frame had none

:class:`FrameSaver` writes it from the tracker loop: :meth:`~FrameSaver.save` only queues the
frame; one background thread compresses (zlib level 1, ~20 ms per 640×480 frame, off the loop's
core) and writes; a full queue drops the frame and counts it, so recording never slows the
tracker. ``index.json`` is rewritten atomically every :data:`INDEX_EVERY_S` and at
:meth:`~FrameSaver.close`; a recording cut off before its first index is still readable (the
reader then takes the frames in file order with the ``t_capture`` stored in each archive).

:class:`ReplaySource` plays it back: frame ``k`` is due at ``t₀ + (t_k − t_first)`` (monotonic
``t₀`` = the first read), or at ``t₀ + k/rate`` with ``--rate``, and carries that nominal time
as ``t_capture``, so the filter sees the recorded frame intervals. A reader that falls behind
gets the overdue frames at once: nothing is skipped, a replay is reproducible.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import queue
import threading
import time
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..config import Config
from ..errors import ConfigError
from .capture import IDENTITY_MAPPING, RGBDFrame

__all__ = ["FORMAT", "VERSION", "INDEX", "INDEX_EVERY_S", "FrameSaver", "ReplaySource",
           "load_index", "load_frame", "open_source"]

log = logging.getLogger(__name__)

FORMAT = "fusion-svc-rgbd"
VERSION = 1
INDEX = "index.json"
#: how often the saver rewrites index.json while recording, s
INDEX_EVERY_S = 5.0


# ---------------------------------------------------------------- archives (pure-ish helpers)

def _npz_bytes(frame: RGBDFrame, *, compresslevel: int) -> bytes:
    """One frame as the bytes of a compressed ``.npz`` (readable by ``numpy.load``)."""
    arrays: dict[str, np.ndarray] = {"t_capture": np.float64(frame.t_capture)}
    if frame.colour is not None:
        arrays["colour"] = np.asarray(frame.colour)
    if frame.depth_mm is not None:
        arrays["depth_mm"] = np.asarray(frame.depth_mm)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED,
                         compresslevel=compresslevel) as zf:
        for name, arr in arrays.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def _check_images(name: str, colour: Any, depth: Any) -> None:
    if colour is not None and not (colour.ndim == 3 and colour.shape[2] == 3
                                   and colour.dtype == np.uint8):
        raise ConfigError(f"replay: {name}: colour expected (H, W, 3) uint8, found "
                          f"{colour.shape} {colour.dtype}")
    if depth is not None and not (depth.ndim == 2 and depth.dtype == np.uint16):
        raise ConfigError(f"replay: {name}: depth_mm expected (h, w) uint16, found "
                          f"{depth.shape} {depth.dtype}")


def load_frame(path: str | os.PathLike) -> tuple[np.ndarray | None, np.ndarray | None, float]:
    """``(colour, depth_mm, t_capture)`` of one frame archive.

    Raises
    ------
    ConfigError
        The file is missing, not an ``.npz``, or holds arrays of the wrong shape or type.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            colour = z["colour"] if "colour" in z.files else None
            depth = z["depth_mm"] if "depth_mm" in z.files else None
            t = float(z["t_capture"]) if "t_capture" in z.files else math.nan
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ConfigError(f"replay: cannot read frame {p}: {exc}") from None
    _check_images(str(p), colour, depth)
    return colour, depth, t


def _entry(n: int, e: Any, where: str) -> dict[str, Any]:
    """Validate one index entry; returns it with defaults filled in."""
    if not isinstance(e, dict):
        raise ConfigError(f"replay: {where}: frames[{n}] expected a table, found {e!r}")
    f, t = e.get("file"), e.get("t_capture")
    if not isinstance(f, str) or "/" in f or f.startswith("."):
        raise ConfigError(f"replay: {where}: frames[{n}].file expected a file name, found {f!r}")
    if not (isinstance(t, (int, float)) and math.isfinite(t)):
        raise ConfigError(f"replay: {where}: frames[{n}].t_capture expected a finite number "
                          f"(s), found {t!r}")
    m = e.get("colour_to_depth", list(IDENTITY_MAPPING))
    if not (isinstance(m, list) and len(m) == 4
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in m)):
        raise ConfigError(f"replay: {where}: frames[{n}].colour_to_depth expected 4 numbers, "
                          f"found {m!r}")
    out = {"file": f, "t_capture": float(t), "colour_to_depth": tuple(float(v) for v in m)}
    for k in ("z_mm", "truth_mm"):
        v = e.get(k)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ConfigError(f"replay: {where}: frames[{n}].{k} expected a number or null, "
                              f"found {v!r}")
        out[k] = None if v is None else float(v)
    return out


def load_index(directory: str | os.PathLike) -> tuple[str | None, list[dict[str, Any]]]:
    """``(sensor, entries)`` of a recording; entries are in play-back order.

    Without ``index.json`` the ``*.npz`` files are taken in name order, with their stored
    ``t_capture`` (a recording cut off before its index was written).

    Raises
    ------
    ConfigError
        Not a recording, a malformed index (names the entry), a missing frame file, or
        timestamps that go backwards.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ConfigError(f"replay: {d} is not a directory")
    ip = d / INDEX
    sensor: str | None = None
    if ip.exists():
        try:
            doc = json.loads(ip.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"replay: {ip}: not valid JSON: {exc}") from None
        if not (isinstance(doc, dict) and doc.get("format") == FORMAT):
            raise ConfigError(f"replay: {ip}: expected format {FORMAT!r}, found "
                              f"{doc.get('format') if isinstance(doc, dict) else doc!r}")
        if doc.get("version") != VERSION:
            raise ConfigError(f"replay: {ip}: expected version {VERSION}, found "
                              f"{doc.get('version')!r}")
        frames = doc.get("frames")
        if not isinstance(frames, list):
            raise ConfigError(f"replay: {ip}: 'frames' expected a list, found {frames!r}")
        sensor = doc.get("sensor") if isinstance(doc.get("sensor"), str) else None
        entries = [_entry(n, e, str(ip)) for n, e in enumerate(frames)]
    else:
        files = sorted(p.name for p in d.glob("*.npz"))
        if not files:
            raise ConfigError(f"replay: {d} holds no {INDEX} and no *.npz frames")
        log.warning("replay: %s has no %s; using the %d frame files in name order", d, INDEX,
                    len(files))
        entries = [{"file": f, "t_capture": load_frame(d / f)[2],
                    "colour_to_depth": IDENTITY_MAPPING, "z_mm": None, "truth_mm": None}
                   for f in files]
    if not entries:
        raise ConfigError(f"replay: {d}: the recording has no frames")
    last = -math.inf
    for n, e in enumerate(entries):
        if not (d / e["file"]).is_file():
            raise ConfigError(f"replay: {d}: frame file {e['file']!r} (frames[{n}]) is missing")
        if not e["t_capture"] >= last:
            raise ConfigError(f"replay: {d}: frames[{n}].t_capture {e['t_capture']} s is "
                              f"before the previous frame's {last} s")
        last = e["t_capture"]
    return sensor, entries


# ---------------------------------------------------------------- writer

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

    def __init__(self, directory: str | os.PathLike, *, sensor: str | None = None,
                 max_queue: int = 8, compresslevel: int = 1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.dir = Path(directory)
        if (self.dir / INDEX).exists() or any(self.dir.glob("*.npz")):
            raise ConfigError(f"--save-frames: {self.dir} already holds a recording; choose "
                              "an empty directory")
        if not 1 <= compresslevel <= 9:
            raise ConfigError(f"--save-frames: compresslevel expected 1..9, found "
                              f"{compresslevel!r}")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--save-frames: cannot create {self.dir}: {exc.strerror}") \
                from None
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
            except OSError as exc:
                self.error = exc
                log.error("--save-frames: writing to %s failed, recording stopped: %s",
                          self.dir, exc)
                return

    def _write(self, k: int, frame: RGBDFrame) -> None:
        name = f"{k:06d}.npz"
        tmp = self.dir / (name + ".part")
        tmp.write_bytes(_npz_bytes(frame, compresslevel=self.compresslevel))
        os.replace(tmp, self.dir / name)
        entry = {"file": name, "t_capture": float(frame.t_capture),
                 "colour_to_depth": [float(v) for v in frame.colour_to_depth],
                 "z_mm": frame.z_mm, "truth_mm": frame.truth_mm}
        with self._lock:
            self._entries.append(entry)
        self.saved += 1
        now = self._clock()
        if now - self._last_index >= INDEX_EVERY_S:
            self._last_index = now
            self._write_index()

    def _write_index(self) -> None:
        with self._lock:
            doc = {"format": FORMAT, "version": VERSION, "sensor": self.sensor,
                   "frames": list(self._entries)}
        tmp = self.dir / (INDEX + ".part")
        tmp.write_text(json.dumps(doc, separators=(",", ":")))
        os.replace(tmp, self.dir / INDEX)

    def close(self, *, timeout_s: float = 30.0) -> None:
        """Write what is queued, then the index (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._q.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("--save-frames: the writer did not finish within %.0f s", timeout_s)
        if self._entries or self.error is None:
            try:
                self._write_index()
            except OSError as exc:
                log.error("--save-frames: cannot write %s: %s", self.dir / INDEX, exc)
        log.info("--save-frames: %d frames saved to %s, %d dropped", self.saved, self.dir,
                 self.dropped)

    def __enter__(self) -> "FrameSaver":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- reader

class ReplaySource:
    """A recording as a :class:`~.capture.Source`.

    Parameters
    ----------
    directory : the recording
    sensor : the tracker's sensor; must match the recording's (when it names one)
    rate_hz : play at this rate instead of the recorded intervals (None: recorded)
    clock, sleep : time source and sleep, injectable for tests
    """

    def __init__(self, directory: str | os.PathLike, *, sensor: str,
                 rate_hz: float | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"replay: rate expected > 0 Hz, found {rate_hz!r}")
        self.dir = Path(directory)
        recorded, self.entries = load_index(self.dir)
        if recorded is not None and recorded != sensor:
            raise ConfigError(f"replay: {self.dir} was recorded by {recorded!r}, found "
                              f"--sensor {sensor!r}")
        self.sensor = sensor
        self.rate_hz = rate_hz
        self._clock, self._sleep = clock, sleep
        self._k = 0
        self._t0: float | None = None
        self._closed = False

    def __len__(self) -> int:
        return len(self.entries)

    def _offset(self, k: int) -> float:
        if self.rate_hz is not None:
            return k / self.rate_hz
        return self.entries[k]["t_capture"] - self.entries[0]["t_capture"]

    def read(self) -> RGBDFrame | None:
        """Wait until the next frame is due and return it; None after the last one.

        Raises
        ------
        ConfigError
            A frame file that cannot be read (names it).
        """
        if self._closed or self._k >= len(self.entries):
            return None
        e = self.entries[self._k]
        colour, depth, _ = load_frame(self.dir / e["file"])
        now = self._clock()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self._offset(self._k)
        if due > now:
            self._sleep(due - now)
        self._k += 1
        return RGBDFrame(colour=colour, depth_mm=depth, t_capture=due,
                         colour_to_depth=e["colour_to_depth"], z_mm=e["z_mm"],
                         truth_mm=e["truth_mm"])

    def close(self) -> None:
        """Stop the replay (idempotent)."""
        self._closed = True


def open_source(arg: str | None, *, sensor: str, config: Config,
                fifo_dir: str | os.PathLike, rate_hz: float | None) -> ReplaySource:
    """Factory used by :func:`~.capture.open_source` for ``replay:PATH``."""
    if not arg:
        raise ConfigError("--source replay: expected replay:PATH, found no path")
    return ReplaySource(arg, sensor=sensor, rate_hz=rate_hz)
