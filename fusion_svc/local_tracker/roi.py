"""Window and size arithmetic of the ROI searches (see :mod:`.detect`): pure functions on boxes."""

from __future__ import annotations

import numpy as np

from .backends import Box

__all__ = ["ROI_SCALE_RANGE", "roi_window", "size_range", "pick_eyes"]

#: the ROI search looks for faces within this factor of the last face size
ROI_SCALE_RANGE = 1.2


def roi_window(face: Box, margin: float, shape: tuple[int, int]) -> Box:
    """Search window around ``face`` (same pixel grid), clipped to an image of ``shape`` (h, w).

    The window extends ``margin·w`` / ``margin·h`` beyond each side of the face box.
    """
    x, y, w, h = face
    mx, my = int(round(margin * w)), int(round(margin * h))
    x0, y0 = max(0, x - mx), max(0, y - my)
    x1, y1 = min(shape[1], x + w + mx), min(shape[0], y + h + my)
    return x0, y0, max(0, x1 - x0), max(0, y1 - y0)


def size_range(w: int, *, factor: float = ROI_SCALE_RANGE, min_px: int = 1) -> tuple[int, int]:
    """(minSize, maxSize) side lengths for a face of side ``w`` px: ``[w/factor, w·factor]``."""
    lo = max(min_px, int(np.floor(w / factor)))
    return lo, max(lo + 1, int(np.ceil(w * factor)))


def pick_eyes(boxes: list[Box], face_cx: float) -> tuple[Box, ...]:
    """At most two eye boxes: the largest, then the largest whose centre is on the other side
    of ``face_cx``; returned left to right."""
    boxes = sorted(boxes, key=lambda b: -b[2] * b[3])
    picked: list[Box] = []
    for b in boxes:
        left = b[0] + b[2] / 2.0 < face_cx
        if not picked or left != (picked[0][0] + picked[0][2] / 2.0 < face_cx):
            picked.append(b)
        if len(picked) == 2:
            break
    return tuple(sorted(picked))
