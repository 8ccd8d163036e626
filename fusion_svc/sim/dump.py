"""A fakenect dump directory written from the simulated Kinect 360.

libfreenect's ``fakenect`` replays a directory recorded by ``fakenect-record`` in place of a
device. The format, as ``fakenect/record.c`` writes and ``fakenect/fakenect.c`` reads it:

- ``INDEX.txt``: one file name per line, in play-back order;
- file names ``<type>-<time>-<timestamp>.<ext>``: ``type`` ``d`` (depth), ``r`` (colour) or
  ``a`` (accelerometer); ``time`` the host time of capture in seconds, printed ``%f`` —
  fakenect sleeps the difference between consecutive ``time`` values, so it sets the play-back
  rate; ``timestamp`` the device's frame timestamp (``%u``), handed unchanged to the frame
  callback (``sync_get_depth()[1]``);
- depth ``d-….pgm``: ``P5 640 480 65535\\n`` then 640×480 raw 11-bit disparity as uint16 in the
  host's byte order (fakenect ``memcpy``\\ s it; little-endian here), 2047 = no return;
- colour ``r-….ppm``: ``P6 640 480 255\\n`` then 640×480×3 bytes RGB;
- accelerometer ``a-….dump``: a ``freenect_raw_tilt_state`` struct (int16 x, y, z in counts,
  819 per g; int8 tilt angle; int32 tilt status; 12 bytes with padding).

Beside them this writer puts ``truth.csv`` (``t_s, time, timestamp, truth_mm``: seconds from
the first frame, the file-name time and timestamp, and the true head depth in mm), which the
tests compare the tracker against.

The frames come from any callable ``frame_at(t_s) -> (colour BGR, depth_mm, truth_mm)``;
:func:`sim_frame_source` builds one from :class:`~fusion_svc.sim.camera.SimCamera` (Xbox 360,
640×480 registered depth) with the head moving on ``rest + A·sin(2π t / T)``. The depth in mm is
turned into disparity with the same Kinect-360 model the camera quantises with, so the dump
holds exactly what a device would send.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import struct
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..config import Config
from ..errors import ConfigError
from ..kinect360 import mm_to_raw11
from .camera import SimCamera

__all__ = [
    "WIDTH",
    "HEIGHT",
    "COUNTS_PER_G",
    "TIMESTAMP_STEP",
    "FrameAt",
    "DumpInfo",
    "dump_name",
    "depth_pgm",
    "colour_ppm",
    "accel_dump",
    "write_fakenect_dump",
    "sim_frame_source",
]

log = logging.getLogger(__name__)

WIDTH, HEIGHT = 640, 480
#: accelerometer counts per g (libfreenect's FREENECT_COUNTS_PER_G)
COUNTS_PER_G = 819
#: device timestamp increment per frame written into the dump (fakenect only passes it on)
TIMESTAMP_STEP = 2_000_000
#: ``frame_at(t_s) -> (colour (480, 640, 3) uint8 BGR, depth_mm (480, 640) uint16, truth_mm)``
FrameAt = Callable[[float], tuple[np.ndarray, np.ndarray, float | None]]


@dataclass(frozen=True, slots=True)
class DumpInfo:
    """What :func:`write_fakenect_dump` wrote: ``path``, ``frames`` (depth frames), ``fps``
    (Hz), ``seconds`` (play-back length, s), ``bytes`` (total size of the frame files)."""

    path: Path
    frames: int
    fps: float
    seconds: float
    bytes: int


def dump_name(kind: str, time_s: float, timestamp: int, ext: str) -> str:
    """File name of one dump entry, as ``fakenect-record`` writes it: ``%c-%f-%u.%s``."""
    if kind not in ("d", "r", "a"):
        raise ValueError(f"kind: expected 'd', 'r' or 'a', found {kind!r}")
    if not 0 <= timestamp < 2**32:
        raise ValueError(f"timestamp: expected a uint32, found {timestamp!r}")
    return f"{kind}-{time_s:f}-{int(timestamp)}.{ext}"


def depth_pgm(depth_mm: np.ndarray) -> bytes:
    """A depth file: header + raw 11-bit disparity (little-endian uint16) of ``depth_mm``
    ((480, 640) uint16 mm, 0 = invalid → 2047)."""
    d = np.asarray(depth_mm)
    if d.shape != (HEIGHT, WIDTH) or d.dtype != np.uint16:
        raise ValueError(
            f"depth_mm: expected ({HEIGHT}, {WIDTH}) uint16, found {d.shape} {d.dtype}"
        )
    raw = mm_to_raw11(d)
    return b"P5 %d %d 65535\n" % (WIDTH, HEIGHT) + raw.astype("<u2").tobytes()


def colour_ppm(colour_bgr: np.ndarray) -> bytes:
    """A colour file: header + RGB bytes of ``colour_bgr`` ((480, 640, 3) uint8 BGR)."""
    c = np.asarray(colour_bgr)
    if c.shape != (HEIGHT, WIDTH, 3) or c.dtype != np.uint8:
        raise ValueError(
            f"colour: expected ({HEIGHT}, {WIDTH}, 3) uint8, found {c.shape} {c.dtype}"
        )
    return b"P6 %d %d 255\n" % (WIDTH, HEIGHT) + np.ascontiguousarray(c[..., ::-1]).tobytes()


def accel_dump(
    accel_counts: tuple[int, int, int] = (0, COUNTS_PER_G, 0),
    *,
    tilt_angle: int = 0,
    tilt_status: int = 0,
) -> bytes:
    """An accelerometer file: ``freenect_raw_tilt_state`` (``<hhhbxi``, 12 bytes).

    The default is a Kinect standing level and still (1 g along its y axis).
    """
    return struct.pack("<hhhbxi", *accel_counts, tilt_angle, tilt_status)


def write_fakenect_dump(
    out_dir: str | os.PathLike,
    frame_at: FrameAt,
    *,
    seconds: float,
    fps: float = 30.0,
    start_time: float = 1.0e9,
    progress: Callable[[int, int], None] | None = None,
) -> DumpInfo:
    """Write a fakenect dump of ``seconds`` s at ``fps`` Hz into ``out_dir``.

    Frame ``k`` is rendered at ``t_s = k/fps`` and written as ``d``, ``r`` and ``a`` entries
    with ``time = start_time + t_s`` and ``timestamp = k·TIMESTAMP_STEP``.

    Parameters
    ----------
    out_dir : directory; created if absent; must not hold an ``INDEX.txt`` already
    frame_at : the frames (see :data:`FrameAt`)
    seconds : length, s (> 0); ``round(seconds·fps)`` frames, at least one
    fps : frame rate, Hz
    start_time : ``time`` of the first frame, s (any value > 0: fakenect uses differences)
    progress : called as ``progress(done, total)`` after each frame

    Raises
    ------
    ConfigError
        ``out_dir`` already holds a dump, or ``seconds`` / ``fps`` out of range.
    """
    if not (math.isfinite(seconds) and 0 < seconds <= 3600):
        raise ConfigError(f"dump: --seconds expected 0 < s <= 3600, found {seconds!r}")
    if not (math.isfinite(fps) and 0 < fps <= 120):
        raise ConfigError(f"dump: fps expected 0 < fps <= 120 Hz, found {fps!r}")
    if not start_time > 0:
        raise ConfigError(f"dump: start_time expected > 0 s, found {start_time!r}")
    out = Path(out_dir)
    if (out / "INDEX.txt").exists():
        raise ConfigError(
            f"dump: {out} already holds a dump (INDEX.txt); choose an empty directory"
        )
    out.mkdir(parents=True, exist_ok=True)
    total = max(1, int(round(seconds * fps)))
    names: list[str] = []
    truth_rows: list[tuple[float, str, int, str]] = []
    size = 0
    accel = accel_dump()
    for k in range(total):
        t_s = k / fps
        colour, depth, truth = frame_at(t_s)
        time_s = start_time + t_s
        stamp = (k * TIMESTAMP_STEP) % 2**32
        for kind, ext, data in (
            ("d", "pgm", depth_pgm(depth)),
            ("r", "ppm", colour_ppm(colour)),
            ("a", "dump", accel),
        ):
            name = dump_name(kind, time_s, stamp, ext)
            (out / name).write_bytes(data)
            names.append(name)
            size += len(data)
        truth_rows.append(
            (t_s, f"{time_s:f}", stamp, "" if truth is None else f"{float(truth):.4f}")
        )
        if progress is not None:
            progress(k + 1, total)
    with (out / "truth.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "time", "timestamp", "truth_mm"))
        w.writerows((f"{t:.6f}", tm, st, tr) for t, tm, st, tr in truth_rows)
    # INDEX.txt last: a half-written directory is not a dump
    (out / "INDEX.txt").write_text("".join(n + "\n" for n in names))
    return DumpInfo(out, total, float(fps), total / fps, size)


def sim_frame_source(
    config: Config,
    *,
    amplitude_mm: float = 5.0,
    period_s: float = 6.0,
    warm_s: float = 60.0,
    base_mm: float | None = None,
) -> FrameAt:
    """Frames of the simulated Kinect 360 with the head on a sine.

    ``truth(t) = base + A·sin(2π t / T)`` mm; the camera renders at camera time
    ``warm_s + t`` (``warm_s`` = how long it has been on: 60 s is past the warm-up drift),
    640×480 colour with registered depth, noise from ``config.sim`` (seeded).

    Raises
    ------
    ConfigError
        A negative amplitude, a non-positive period or warm time, or a base depth outside
        the camera's range.
    """
    base = config.sim.rest_mm if base_mm is None else float(base_mm)
    if not (math.isfinite(amplitude_mm) and amplitude_mm >= 0):
        raise ConfigError(f"dump: amplitude expected >= 0 mm, found {amplitude_mm!r}")
    if not (math.isfinite(period_s) and period_s > 0):
        raise ConfigError(f"dump: period expected > 0 s, found {period_s!r}")
    if not (math.isfinite(warm_s) and warm_s >= 0):
        raise ConfigError(f"dump: warm time expected >= 0 s, found {warm_s!r}")
    if not (400.0 <= base - amplitude_mm and base + amplitude_mm <= 4000.0):
        raise ConfigError(f"dump: head depth {base} ± {amplitude_mm} mm outside 400..4000 mm")
    sensor_cfg = replace(config.tracker.sensors["xbox360"], width=WIDTH, height=HEIGHT)
    cam = SimCamera("xbox360", sensor_cfg, config.sim)
    rng = cam.rng()

    def frame_at(t_s: float) -> tuple[np.ndarray, np.ndarray, float]:
        truth = base + amplitude_mm * math.sin(2.0 * math.pi * t_s / period_s)
        f = cam.render(truth, warm_s + t_s, rng)
        return f.colour, f.depth_mm, f.truth_mm

    return frame_at
