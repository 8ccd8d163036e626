"""``--source replay:PATH`` and ``--save-frames DIR``: the project's own RGB-D recordings.

A recording is a directory::

    DIR/index.json       {"format": "fusion-svc-rgbd", "version": 1, "sensor": "xbox360",
                          "frames": [{"file": "000000.npz", "t_capture": 12.345,
                                      "colour_to_depth": [sx, sy, ox, oy],
                                      "z_mm": null, "truth_mm": 700.0}, ...]}
    DIR/000000.npz ...   one compressed numpy archive per frame: ``colour`` ((H, W, 3) uint8
                          BGR), ``depth_mm`` ((h, w) uint16 mm, 0 = invalid), ``t_capture``
                          (float64 s); an array is absent where the frame had none

:class:`~.frame_saver.FrameSaver` writes it from the tracker loop:
:meth:`~.frame_saver.FrameSaver.save` only queues the frame; one background thread compresses
(zlib level 1, ~20 ms per 640×480 frame, off the loop's core) and writes; a full queue drops the
frame and counts it, so recording never slows the tracker. ``index.json`` is rewritten atomically
every :data:`INDEX_EVERY_S` and at :meth:`~.frame_saver.FrameSaver.close`; a recording cut off
before its first index is still readable (the reader then takes the frames in file order with the
``t_capture`` stored in each archive).

:class:`ReplaySource` plays it back through :class:`~.pacing.Pacer`: frame ``k`` is due the
recorded interval ``t_k − t_{k−1}`` (or ``1/rate`` with ``--rate``) after the previous one and
carries the time it was delivered as ``t_capture``, like a live camera's frame; a reader that
falls more than one period behind restarts the schedule (every frame is still delivered, late
ones stamped when they are). A frame file that cannot be read is skipped, counted in
:attr:`ReplaySource.bad` and logged at most every :data:`LOG_EVERY_S`; the next frame keeps
its place in the recorded timeline.

"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import time
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..config import Config
from ..errors import ConfigError
from .capture import IDENTITY_MAPPING, RGBDFrame
from .pacing import Pacer

__all__ = [
    "FORMAT",
    "VERSION",
    "INDEX",
    "INDEX_EVERY_S",
    "LOG_EVERY_S",
    "ReplaySource",
    "load_index",
    "load_frame",
    "npz_bytes",
    "open_source",
]

log = logging.getLogger(__name__)

FORMAT = "fusion-svc-rgbd"
VERSION = 1
INDEX = "index.json"
#: how often the saver (:mod:`.frame_saver`) rewrites index.json while recording, s
INDEX_EVERY_S = 5.0
#: a repeated warning (unreadable replay frames) is logged at most this often, s
LOG_EVERY_S = 5.0
#: nominal rate of a recording without two distinct timestamps, Hz
_DEFAULT_RATE_HZ = 30.0


# ---------------------------------------------------------------- archives (pure-ish helpers)


def npz_bytes(frame: RGBDFrame, *, compresslevel: int) -> bytes:
    """One frame as the bytes of a compressed ``.npz`` (readable by ``numpy.load``)."""
    arrays: dict[str, np.ndarray] = {"t_capture": np.float64(frame.t_capture)}
    if frame.colour is not None:
        arrays["colour"] = np.asarray(frame.colour)
    if frame.depth_mm is not None:
        arrays["depth_mm"] = np.asarray(frame.depth_mm)
    buf = io.BytesIO()
    with zipfile.ZipFile(
        buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=compresslevel
    ) as zf:
        for name, arr in arrays.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def _check_images(name: str, colour: Any, depth: Any) -> None:
    if colour is not None and not (
        colour.ndim == 3 and colour.shape[2] == 3 and colour.dtype == np.uint8
    ):
        raise ConfigError(
            f"replay: {name}: colour expected (H, W, 3) uint8, found {colour.shape} {colour.dtype}"
        )
    if depth is not None and not (depth.ndim == 2 and depth.dtype == np.uint16):
        raise ConfigError(
            f"replay: {name}: depth_mm expected (h, w) uint16, found {depth.shape} {depth.dtype}"
        )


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
        raise ConfigError(
            f"replay: {where}: frames[{n}].t_capture expected a finite number (s), found {t!r}"
        )
    m = e.get("colour_to_depth", list(IDENTITY_MAPPING))
    if not (
        isinstance(m, list)
        and len(m) == 4
        and all(isinstance(v, (int, float)) and math.isfinite(v) for v in m)
    ):
        raise ConfigError(
            f"replay: {where}: frames[{n}].colour_to_depth expected 4 numbers, found {m!r}"
        )
    out = {"file": f, "t_capture": float(t), "colour_to_depth": tuple(float(v) for v in m)}
    for k in ("z_mm", "truth_mm"):
        v = e.get(k)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ConfigError(
                f"replay: {where}: frames[{n}].{k} expected a number or null, found {v!r}"
            )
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
            raise ConfigError(
                f"replay: {ip}: expected format {FORMAT!r}, found "
                f"{doc.get('format') if isinstance(doc, dict) else doc!r}"
            )
        if doc.get("version") != VERSION:
            raise ConfigError(
                f"replay: {ip}: expected version {VERSION}, found {doc.get('version')!r}"
            )
        frames = doc.get("frames")
        if not isinstance(frames, list):
            raise ConfigError(f"replay: {ip}: 'frames' expected a list, found {frames!r}")
        sensor = doc.get("sensor") if isinstance(doc.get("sensor"), str) else None
        entries = [_entry(n, e, str(ip)) for n, e in enumerate(frames)]
    else:
        files = sorted(p.name for p in d.glob("*.npz"))
        if not files:
            raise ConfigError(f"replay: {d} holds no {INDEX} and no *.npz frames")
        log.warning(
            "replay: %s has no %s; using the %d frame files in name order", d, INDEX, len(files)
        )
        entries = [
            {
                "file": f,
                "t_capture": load_frame(d / f)[2],
                "colour_to_depth": IDENTITY_MAPPING,
                "z_mm": None,
                "truth_mm": None,
            }
            for f in files
        ]
    if not entries:
        raise ConfigError(f"replay: {d}: the recording has no frames")
    last = -math.inf
    for n, e in enumerate(entries):
        if not (d / e["file"]).is_file():
            raise ConfigError(f"replay: {d}: frame file {e['file']!r} (frames[{n}]) is missing")
        if not e["t_capture"] >= last:
            raise ConfigError(
                f"replay: {d}: frames[{n}].t_capture {e['t_capture']} s is "
                f"before the previous frame's {last} s"
            )
        last = e["t_capture"]
    return sensor, entries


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

    def __init__(
        self,
        directory: str | os.PathLike,
        *,
        sensor: str,
        rate_hz: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"replay: rate expected > 0 Hz, found {rate_hz!r}")
        self.dir = Path(directory)
        recorded, self.entries = load_index(self.dir)
        if recorded is not None and recorded != sensor:
            raise ConfigError(
                f"replay: {self.dir} was recorded by {recorded!r}, found --sensor {sensor!r}"
            )
        self.sensor = sensor
        self.rate_hz = rate_hz
        self._clock = clock
        self.pacer = Pacer(rate_hz or _nominal_rate(self.entries), clock=clock, sleep=sleep)
        self._k = 0
        self._last: int | None = None  # the last frame delivered
        self._last_log = -math.inf
        self.bad = 0
        self._closed = False

    def __len__(self) -> int:
        return len(self.entries)

    def _offset(self, k: int) -> float:
        if self.rate_hz is not None:
            return k / self.rate_hz
        return self.entries[k]["t_capture"] - self.entries[0]["t_capture"]

    def read(self) -> RGBDFrame | None:
        """Wait until the next readable frame is due and return it; None after the last one.
        Unreadable frame files are skipped (see the module notes)."""
        while not self._closed and self._k < len(self.entries):
            k = self._k
            self._k += 1  # first: a bad file must not be retried for ever
            e = self.entries[k]
            try:
                colour, depth, _ = load_frame(self.dir / e["file"])
            except ConfigError as exc:
                self._skip(exc)
                continue
            dt = None if self._last is None else self._offset(k) - self._offset(self._last)
            self._last = k
            t = self.pacer.wait(dt)
            return RGBDFrame(
                colour=colour,
                depth_mm=depth,
                t_capture=t,
                colour_to_depth=e["colour_to_depth"],
                z_mm=e["z_mm"],
                truth_mm=e["truth_mm"],
            )
        return None

    def _skip(self, exc: ConfigError) -> None:
        self.bad += 1
        now = self._clock()
        if now - self._last_log >= LOG_EVERY_S:
            self._last_log = now
            log.warning("%s; skipped (%d unreadable frame(s) so far)", exc, self.bad)

    def close(self) -> None:
        """Stop the replay (idempotent)."""
        self._closed = True


def _nominal_rate(entries: list[dict[str, Any]]) -> float:
    """1 / the median positive recorded interval, Hz (:data:`_DEFAULT_RATE_HZ` without one)."""
    t = np.array([e["t_capture"] for e in entries], dtype=np.float64)
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else _DEFAULT_RATE_HZ


def open_source(
    arg: str | None,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None,
) -> ReplaySource:
    """Factory used by :func:`~.capture.open_source` for ``replay:PATH``."""
    if not arg:
        raise ConfigError("--source replay: expected replay:PATH, found no path")
    return ReplaySource(arg, sensor=sensor, rate_hz=rate_hz)
