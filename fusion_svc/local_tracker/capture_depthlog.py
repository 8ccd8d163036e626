"""``--source depth-log:PATH``: a one-number-per-line depth log played into the local filter.

For filter work on real camera noise (e.g. ``../shared/data/srs2015/sensor_logs/static``): each
line of the file is one depth measurement ``z`` (mm, the face depth the original tracker
logged); blank lines are skipped (some logs have them between numbers). The source emits one
:class:`~.capture.RGBDFrame` per value with ``z_mm`` set and no images, so the tracker bypasses
detection and depth extraction and feeds ``z`` straight to its Kalman filter.

Timing: samples are paced by :class:`~.pacing.Pacer` at ``rate`` and carry the time they were
delivered as ``t_capture``, like a live camera's frames; a reader that falls more than one period
behind restarts the schedule (no sample is dropped, the late one is stamped when it is
delivered). A value of 0 is a logged dropout: the frame has ``z_mm = None``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..config import Config
from ..errors import ConfigError
from .capture import RGBDFrame
from .pacing import Pacer

__all__ = ["DEFAULT_RATE_HZ", "read_depth_log", "parse_depth_log", "DepthLogSource", "open_source"]

#: play-back rate when ``--rate`` is not given, Hz (the cameras' frame rate)
DEFAULT_RATE_HZ = 30.0
#: largest plausible depth in a log, mm (the wire's bound)
_MAX_MM = 10_000.0


def parse_depth_log(lines: list[str], *, name: str = "<depth log>") -> np.ndarray:
    """Parse the lines of a depth log into depths in mm.

    Parameters
    ----------
    lines : the file's lines (with or without line ends)
    name : the file name used in error messages

    Returns
    -------
    (n,) float64 array, mm; 0 marks a dropout.

    Raises
    ------
    ConfigError
        A line that is not one finite number in ``0..10000`` mm (names file and 1-based line),
        or a log with no number at all.
    """
    values: list[float] = []
    for n, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        try:
            v = float(text)
        except ValueError:
            raise ConfigError(
                f"depth log {name}: line {n}: expected one depth in mm, found {text[:40]!r}"
            ) from None
        if not (math.isfinite(v) and 0.0 <= v <= _MAX_MM):
            raise ConfigError(
                f"depth log {name}: line {n}: expected a depth in 0..{_MAX_MM:g} "
                f"mm, found {text[:40]!r}"
            )
        values.append(v)
    if not values:
        raise ConfigError(f"depth log {name}: expected at least one depth, found none")
    return np.asarray(values, dtype=np.float64)


def read_depth_log(path: str | os.PathLike) -> np.ndarray:
    """Read the depth log at ``path`` (see :func:`parse_depth_log`).

    Raises
    ------
    ConfigError
        The file cannot be read, or a line is bad.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ConfigError(f"depth log {p}: cannot read: {why}") from None
    return parse_depth_log(text.splitlines(), name=str(p))


class DepthLogSource:
    """A depth log as a :class:`~.capture.Source` (measurements only, no images).

    Parameters
    ----------
    values : depths in mm, one per sample (0 = dropout)
    sensor : the sensor the log stands for (``xbox360`` | ``kinect_v2``)
    rate_hz : samples per second, Hz
    clock, sleep : time source and sleep, injectable for tests
    """

    def __init__(
        self,
        values: np.ndarray,
        *,
        sensor: str,
        rate_hz: float = DEFAULT_RATE_HZ,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"depth log: rate expected > 0 Hz, found {rate_hz!r}")
        self.sensor = sensor
        self.values = np.asarray(values, dtype=np.float64)
        self.period_s = 1.0 / rate_hz
        self.pacer = Pacer(rate_hz, clock=clock, sleep=sleep)
        self._k = 0
        self._closed = False

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def read(self) -> RGBDFrame | None:
        """Wait until the next sample is due and return it; None after the last one."""
        if self._closed or self._k >= len(self):
            return None
        v = float(self.values[self._k])
        self._k += 1
        t = self.pacer.wait()
        return RGBDFrame(colour=None, depth_mm=None, t_capture=t, z_mm=v if v > 0.0 else None)

    def close(self) -> None:
        """Stop the stream (idempotent)."""
        self._closed = True


def open_source(
    arg: str | None,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None,
) -> DepthLogSource:
    """Factory used by :func:`~.capture.open_source` for ``depth-log:PATH``."""
    if not arg:
        raise ConfigError("--source depth-log: expected depth-log:PATH, found no path")
    return DepthLogSource(
        read_depth_log(arg),
        sensor=sensor,
        rate_hz=rate_hz if rate_hz is not None else DEFAULT_RATE_HZ,
    )
