"""The Kinect Xbox 360's disparity model: raw 11-bit disparity ↔ depth in mm.

The Kinect 360 reports depth as a raw 11-bit disparity value ``r`` (0..2046; 2047 = no
return). The OpenKinect model (N. Burrus' calibration) maps it to depth:

.. math::

    z = \\frac{1000}{a r + b}\\ \\text{mm},\\qquad
    r = \\operatorname{round}\\Big(\\frac{1000 / z - b}{a}\\Big),\\qquad
    a = -0.0030711016,\\ b = 3.3309495161

so a disparity step is ``|dz/dr| = -a z² / 1000`` mm (≈ 1.5 mm at 0.7 m). Depths beyond
:data:`MAX_MM` (where ``a r + b`` approaches 0) count as invalid, like 2047.

This one module is used by the capture side (:mod:`fusion_svc.local_tracker.capture_freenect`,
converting a fakenect dump or a ``DEPTH_11BIT`` stream) and by the simulator
(:mod:`fusion_svc.sim.camera`, which quantises its Xbox depth through the same model, and
:mod:`fusion_svc.sim.dump`, which writes raw disparity), so the two can never disagree. It is a
sensor model, not a tracker step, so it sits at the top level where both sides import it and
neither imports the other.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "RAW_A",
    "RAW_B",
    "RAW11_INVALID",
    "MAX_MM",
    "raw11_depth_mm",
    "mm_to_raw11",
    "raw11_lut",
    "raw11_to_mm",
]

#: model slope a (per raw unit, in 1/m)
RAW_A = -0.0030711016
#: model offset b (1/m)
RAW_B = 3.3309495161
#: raw disparity value of a pixel with no return
RAW11_INVALID = 2047
#: largest depth the model is used for, mm; beyond it a value is invalid (0)
MAX_MM = 10_000.0


def raw11_depth_mm(raw: np.ndarray | int) -> np.ndarray:
    """Depth in mm (float64, exact model, 0 = invalid) of raw disparity ``raw``.

    ``z = 1000 / (a·raw + b)``; 0 where ``raw ≥ 2047`` or ``z`` is not in ``(0, MAX_MM]``.
    """
    r = np.asarray(raw, dtype=np.float64)
    den = RAW_A * r + RAW_B
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(den > 0, 1000.0 / np.where(den > 0, den, 1.0), 0.0)
    return np.where((r < RAW11_INVALID) & (z <= MAX_MM), z, 0.0)


def mm_to_raw11(depth_mm: np.ndarray | float) -> np.ndarray:
    """Raw 11-bit disparity (uint16) of a depth in mm (the inverse of :func:`raw11_depth_mm`).

    ``raw = round((1000/z − b)/a)``, clipped to 0..2046; depths ≤ 0 give :data:`RAW11_INVALID`.
    """
    z = np.asarray(depth_mm, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        raw = np.rint((1000.0 / z - RAW_B) / RAW_A)
    raw = np.where(z > 0, np.clip(raw, 0, RAW11_INVALID - 1), RAW11_INVALID)
    return raw.astype(np.uint16)


def raw11_lut() -> np.ndarray:
    """Lookup table raw disparity → depth in whole mm (uint16, 0 = invalid), 2048 entries,
    read-only: ``lut[r] = round(raw11_depth_mm(r))``."""
    lut = np.rint(raw11_depth_mm(np.arange(RAW11_INVALID + 1))).astype(np.uint16)
    lut.setflags(write=False)
    return lut


_LUT = raw11_lut()


def raw11_to_mm(raw: np.ndarray) -> np.ndarray:
    """Depth image in whole mm (uint16, 0 = invalid) of a raw disparity image (a new array).

    Values above 2047 (not produced by the device) are treated as invalid.

    Raises
    ------
    ValueError
        ``raw`` is not a uint16 array.
    """
    r = np.asarray(raw)
    if r.dtype != np.uint16:
        raise ValueError(f"raw: expected a uint16 disparity image, found dtype {r.dtype}")
    return _LUT[np.minimum(r, RAW11_INVALID)]
