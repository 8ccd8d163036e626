"""Depth at the face: the median of valid depth pixels in small windows, then calibration.

For each measurement point (the eye centres; the face centre when no eye was found), in
colour pixels, the depth pixel is ``(s_x·x + o_x, s_y·y + o_y)`` (the frame's explicit
``colour_to_depth`` mapping). The pixels of a ``n×n`` window (``n = depth_window_px``) centred
there are pooled over all points; the valid ones (non-zero and within
``[depth_min_mm, depth_max_mm]``) give

.. math:: z = a · \\operatorname{median}\\{D(u, v)\\ \\text{valid}\\} + b

with the sensor's calibration ``a = depth_scale``, ``b = depth_offset_mm`` (into the v2 frame).
No valid pixel at all is a measurement dropout: ``None``, never 0.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..config import SensorConfig, TrackerConfig
from .capture import map_colour_to_depth
from .detect import Detection

__all__ = ["window_median", "measurement_points", "measure_depth", "calibrate"]


def window_median(
    depth_mm: np.ndarray,
    points: Iterable[tuple[float, float]],
    *,
    window_px: int,
    min_mm: float,
    max_mm: float,
) -> float | None:
    """Median (mm) of the valid pixels of ``window_px``-square windows at ``points``.

    Parameters
    ----------
    depth_mm : (h, w) uint16 depth image, mm, 0 = invalid
    points : window centres in depth pixels (x, y); windows are clipped to the image
    window_px : side of each window, px (odd sizes are centred exactly)
    min_mm, max_mm : valid range, mm (inclusive)

    Returns
    -------
    float or None
        The median over all valid pixels of all windows, mm; None if there is none.
    """
    if depth_mm.ndim != 2:
        raise ValueError(f"depth_mm: expected a 2-D image, found shape {depth_mm.shape}")
    h, w = depth_mm.shape
    half = window_px // 2
    chunks = []
    for x, y in points:
        cx, cy = int(round(x)), int(round(y))
        x0, y0 = max(0, cx - half), max(0, cy - half)
        x1, y1 = min(w, cx - half + window_px), min(h, cy - half + window_px)
        if x0 < x1 and y0 < y1:
            chunks.append(depth_mm[y0:y1, x0:x1].ravel())
    if not chunks:
        return None
    v = np.concatenate(chunks)
    v = v[(v > 0) & (v >= min_mm) & (v <= max_mm)]
    if v.size == 0:
        return None
    return float(np.median(v))


def measurement_points(det: Detection) -> tuple[tuple[float, float], ...]:
    """Where to read the depth, colour px: the eye centres, else the face centre, else none."""
    if det.eyes:
        return det.eyes
    c = det.face_centre
    return () if c is None else (c,)


def calibrate(d_mm: float, sensor_cfg: SensorConfig) -> float:
    """``a·d + b`` with the sensor's ``depth_scale`` (a) and ``depth_offset_mm`` (b), mm."""
    return sensor_cfg.depth_scale * d_mm + sensor_cfg.depth_offset_mm


def measure_depth(
    depth_mm: np.ndarray,
    det: Detection,
    colour_to_depth: tuple[float, float, float, float],
    tracker_cfg: TrackerConfig,
    sensor_cfg: SensorConfig,
) -> float | None:
    """The calibrated depth measurement of one frame, mm, or None (no face / no valid depth).

    The window and range come from ``tracker_cfg`` (``depth_window_px``, ``depth_min_mm``,
    ``depth_max_mm``); the range applies to the raw sensor depth, before calibration.
    """
    pts = measurement_points(det)
    if not pts:
        return None
    d = window_median(
        depth_mm,
        [map_colour_to_depth(x, y, colour_to_depth) for x, y in pts],
        window_px=tracker_cfg.depth_window_px,
        min_mm=tracker_cfg.depth_min_mm,
        max_mm=tracker_cfg.depth_max_mm,
    )
    return None if d is None else calibrate(d, sensor_cfg)
