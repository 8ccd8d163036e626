"""Face and eye detection: Haar cascades with ROI tracking.

Pipeline per frame (colour, BGR, full resolution ``W×H``):

1. grey + ``equalizeHist`` (full resolution; the eyes are searched on it);
2. downsample by ``TrackerConfig.downsample`` with linear interpolation (``INTER_LINEAR``);
3. face cascade (``SensorConfig.face_cascade``) on the small image, either

   - **full** search: the whole image, sizes ``min_face_px`` and up; or
   - **ROI** search: a window around the last face (``roi_margin`` × its size on each side),
     sizes ``[w/ROI_SCALE_RANGE, w·ROI_SCALE_RANGE]`` only, with the finer pyramid
     ``roi_scale_factor`` / ``roi_min_neighbors`` (cheap over so few sizes; it keeps blurred,
     dim or partly occluded faces). The sizes within :data:`ROI_NARROW_RANGE` of ``w`` are
     tried first (about half the pyramid levels, and the face-like windows that cost most of
     a search lie on them); only when they find no face is the whole range searched. On a miss
     the same window is searched once more at full resolution (twice the detail), then the
     whole image. A full search also runs on the
     first frame and every ``full_search_every`` frames;

4. eye cascade (``TrackerConfig.eye_cascade``) at full resolution in the upper half of the
   face box (the band :data:`EYE_BAND` of it, sizes :data:`EYE_SIZE` of the face width), at
   most two eyes (one each side of the face centre). With ROI tracking, once both eyes were
   found, each is searched next only in a small window where it was relative to the face box
   (:data:`EYE_ROI_MARGIN`, sizes within :data:`ROI_SCALE_RANGE`); the band search runs
   when that fails.

**Background search** (``background=True``, the tracker process's default): the full-image
search is the slow step (the whole pyramid of the whole image, several times an ROI frame), so
it runs in a worker thread (:class:`~.search_worker.SearchWorker`; OpenCV releases the GIL inside
``detectMultiScale``) and never delays the frame being tracked:

- while the ROI tracks the face, the forced search every ``full_search_every`` frames is
  handed to the worker on the current downsampled image and the frame goes on with its ROI
  search; when the worker's boxes come back (a frame or two later, more on a busy machine) the
  nearest one replaces the ROI's face only if *no* box of the full search overlaps it (IoU
  above :data:`ADOPT_IOU`: the ROI had locked onto something the full search does not call a
  face), since the ROI's box is the fresher;
- when the ROI misses (the face left the window) or there is no face (a first search found
  none), the frame reports no face (``searched = "none"`` if nothing ran), the worker searches
  the whole image, and the ROI keeps trying around the last face meanwhile; the worker's first
  box is adopted on the next frame;
- only the very first frame is searched inline (there is no track yet that it could delay).

The price is a frame or two without a face after a loss (the inline search would have found
it in the same frame); ``fusion-svc bench tracker`` runs both side by side (``roi`` inline,
``roi_background``) with the detection rates.

The returned :class:`Detection` is in full-resolution colour pixels. The cascade calls go
through a backend object (:mod:`.backends`: CPU, OpenCL through ``cv2.UMat``, CUDA), so that
all of them share the same ROI logic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..config import SensorConfig, TrackerConfig
from ..errors import ConfigError
from .backends import Box, CascadeBackend, CpuBackend
from .roi import ROI_SCALE_RANGE, pick_eyes, roi_window, size_range
from .search_worker import SearchWorker, box_iou

__all__ = [
    "Detection",
    "FaceDetector",
    "CascadeBackend",
    "CpuBackend",
    "Box",
    "roi_window",
    "size_range",
    "load_cascade",
    "cascade_path",
    "pick_eyes",
    "ROI_SCALE_RANGE",
    "EYE_BAND",
    "EYE_SIZE",
    "EYE_SCALE_FACTOR",
    "EYE_MIN_NEIGHBORS",
    "EYE_ROI_MARGIN",
    "ADOPT_IOU",
    "ROI_NARROW_RANGE",
]

#: eyes are searched in this band of the face box height (fractions from its top)
EYE_BAND = (0.15, 0.55)
#: eye sizes searched, as fractions of the face box width (the eyes are ≈ 0.22-0.25 of it)
EYE_SIZE = (0.15, 0.32)
#: eye cascade parameters (a coarser pyramid than the face: the size range is narrow)
EYE_SCALE_FACTOR = 1.15
EYE_MIN_NEIGHBORS = 2
#: eye ROI: a window this many eye sizes beyond each side of the last eye's predicted box
EYE_ROI_MARGIN = 0.2
#: the ROI face search first tries sizes within this factor of the last face (fewer pyramid
#: levels: a face changes size by well under 1 % between frames), then, on a miss, the whole
#: ``ROI_SCALE_RANGE``; None: only the latter
ROI_NARROW_RANGE: float | None = 1.1
#: a background full search's face replaces the ROI's only when none of its boxes overlaps the
#: ROI's face by more than this IoU (a moving face's box from a few frames back still does)
ADOPT_IOU = 0.05


@dataclass(frozen=True, slots=True)
class Detection:
    """The result of one frame.

    Attributes
    ----------
    face : (x, y, w, h) in full-resolution colour px, or None (no face)
    eyes : eye centres (x, y), colour px, 0..2 of them, left to right in the image
    searched : ``full`` | ``roi`` | ``none``, the kind of face search that ran on this frame
        (``none``: no face to track, the full search runs in the background)
    ms : float, ms spent in :meth:`FaceDetector.detect` (pre-processing included)
    ms_face, ms_eyes : ms spent in the face and the eye cascades
    backend : ``cpu`` | ``opencl`` | ``cuda``
    """

    face: Box | None
    eyes: tuple[tuple[float, float], ...]
    searched: str
    ms: float
    ms_face: float = 0.0
    ms_eyes: float = 0.0
    backend: str = "cpu"

    @property
    def found(self) -> bool:
        return self.face is not None

    @property
    def face_centre(self) -> tuple[float, float] | None:
        """Centre of the face box, colour px, or None."""
        if self.face is None:
            return None
        x, y, w, h = self.face
        return x + w / 2.0, y + h / 2.0


def cascade_path(name: str) -> Path:
    """The file of cascade ``name``: a path, or a file name in ``cv2.data.haarcascades``."""
    p = Path(name)
    return p if (p.is_absolute() or p.exists()) else Path(cv2.data.haarcascades) / name


def load_cascade(name: str) -> cv2.CascadeClassifier:
    """A Haar cascade by file name in ``cv2.data.haarcascades`` or by path.

    Raises :class:`ConfigError` naming the file when it is missing or does not load.
    """
    path = cascade_path(name)
    if not path.is_file():
        raise ConfigError(f"cascade {name!r}: no such file (looked for {path})")
    try:
        c = cv2.CascadeClassifier(str(path))
    except (cv2.error, SystemError) as exc:
        raise ConfigError(
            f"cascade {name!r}: {path} is not a valid OpenCV cascade ({exc})"
        ) from None
    if c.empty():
        raise ConfigError(f"cascade {name!r}: {path} is not a valid OpenCV cascade")
    return c


def _centre(b: Box) -> tuple[float, float]:
    return b[0] + b[2] / 2.0, b[1] + b[3] / 2.0


class FaceDetector:
    """Haar face + eye detector with ROI tracking (one instance per camera; it remembers the
    last face).

    Parameters
    ----------
    tracker_cfg : :class:`~fusion_svc.config.TrackerConfig` (downsample, Haar parameters, ROI)
    sensor_cfg : :class:`~fusion_svc.config.SensorConfig` (face cascade)
    backend : a :class:`CascadeBackend` (default: CPU)
    roi : False disables ROI tracking (every frame is a full search)
    eyes : False skips the eye search
    background : run the full-image searches in a :class:`~.search_worker.SearchWorker`
        thread (see the module docstring); call :meth:`close` when done
    """

    def __init__(
        self,
        tracker_cfg: TrackerConfig,
        sensor_cfg: SensorConfig,
        *,
        backend: CascadeBackend | None = None,
        roi: bool = True,
        eyes: bool = True,
        background: bool = False,
    ) -> None:
        self.cfg = tracker_cfg
        self.backend = backend or CpuBackend()
        self.face_cascade = load_cascade(sensor_cfg.face_cascade)
        self.eye_cascade = load_cascade(tracker_cfg.eye_cascade) if eyes else None
        register = getattr(self.backend, "register", None)  # the CUDA backend re-loads files
        if register is not None:
            register(self.face_cascade, str(cascade_path(sensor_cfg.face_cascade)))
            if self.eye_cascade is not None:
                register(self.eye_cascade, str(cascade_path(tracker_cfg.eye_cascade)))
        self.roi = roi
        self._last: Box | None = None  # last face, downsampled px
        self._last_eyes: tuple[tuple[float, float, float], ...] = ()  # (x, y, size) / face
        self._since_full = 0
        self._roi_missed = False  # background mode: the ROI lost the face, the worker searches
        self._searched_once = False  # background mode: the first frame is searched inline
        self.worker: SearchWorker | None = None
        if background and roi:
            self.worker = SearchWorker(self._worker_search)
        self._face_cascade_name = sensor_cfg.face_cascade
        self._worker_cascade: cv2.CascadeClassifier | None = None

    def close(self) -> None:
        """Stop the background worker (if any)."""
        if self.worker is not None:
            self.worker.close()

    def detect(self, colour: np.ndarray) -> Detection:
        """Detect the face and eyes in one BGR (or grey) frame."""
        t0 = time.perf_counter()
        if colour.ndim == 3:
            grey = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
        else:
            grey = colour
        grey = cv2.equalizeHist(grey)
        k = self.cfg.downsample
        small = (
            grey
            if k == 1.0
            else cv2.resize(
                grey,
                (int(round(grey.shape[1] / k)), int(round(grey.shape[0] / k))),
                interpolation=cv2.INTER_LINEAR,
            )
        )
        fx, fy = grey.shape[1] / small.shape[1], grey.shape[0] / small.shape[0]
        t1 = time.perf_counter()
        face_s, searched = self._find_face(small, grey, (fx, fy))
        t2 = time.perf_counter()
        face = eyes = None
        if face_s is not None:
            x, y, w, h = face_s
            face = (int(round(x * fx)), int(round(y * fy)), int(round(w * fx)), int(round(h * fy)))
            eyes = self._find_eyes(grey, face)
        t3 = time.perf_counter()
        return Detection(
            face,
            eyes or (),
            searched,
            (t3 - t0) * 1e3,
            (t2 - t1) * 1e3,
            (t3 - t2) * 1e3,
            self.backend.name,
        )

    # ------------------------------------------------------------ steps

    def _find_face(
        self, small: np.ndarray, grey: np.ndarray, scale: tuple[float, float]
    ) -> tuple[Box | None, str]:
        if self.worker is not None:
            return self._find_face_background(small, grey, scale, self.worker)
        c = self.cfg
        if self.roi and self._last is not None and self._since_full < c.full_search_every:
            self._since_full += 1
            found = self._roi_or_retry(small, grey, scale)
            if found:
                best = self._nearest(found)
                self._last = tuple(int(round(v)) for v in best)  # type: ignore[assignment]
                return self._last, "roi"
            # lost in the window: fall through to a full search in the same frame
        self._since_full = 0
        found = self._full_search(self.face_cascade, small)
        best = (
            (
                self._nearest(found)
                if self._last is not None
                else max(found, key=lambda b: b[2] * b[3])
            )
            if found
            else None
        )
        self._last = best
        return best, "full"

    def _full_search(self, cascade: cv2.CascadeClassifier, small: np.ndarray) -> list[Box]:
        c = self.cfg
        return self.backend.detect(
            cascade,
            self.backend.upload(small),
            scale_factor=c.scale_factor,
            min_neighbors=c.min_neighbors,
            min_size=c.min_face_px,
        )

    def _worker_search(self, small: np.ndarray) -> list[Box]:
        """A full search in the worker thread, on the worker's own cascade (a cascade is not
        thread-safe), loaded there on the first search: not on the start-up's path."""
        if self._worker_cascade is None:
            name = self._face_cascade_name
            self._worker_cascade = load_cascade(name)
            register = getattr(self.backend, "register", None)  # the CUDA backend re-loads
            if register is not None:
                register(self._worker_cascade, str(cascade_path(name)))
        return self._full_search(self._worker_cascade, small)

    def _roi_or_retry(self, small: np.ndarray, grey: np.ndarray, scale) -> list[Box]:
        """The ROI search around the last face, retried at full resolution on a miss."""
        found = self._roi_search(small, self._last)
        if not found and self.cfg.downsample > 1.0:
            # retry the same window at full resolution (twice the detail; only on a miss)
            fx, fy = scale
            lx, ly, lw, lh = self._last
            big = (int(lx * fx), int(ly * fy), int(lw * fx), int(lh * fy))
            found = [(x / fx, y / fy, w / fx, h / fy) for x, y, w, h in self._roi_search(grey, big)]
        return found

    def _find_face_background(
        self, small: np.ndarray, grey: np.ndarray, scale, worker: SearchWorker
    ) -> tuple[Box | None, str]:
        """ROI tracking in this thread, every full search in ``worker`` (module docstring)."""
        boxes = worker.take()
        if boxes:  # a full search finished since the last frame
            best = (
                self._nearest(boxes)
                if self._last is not None
                else max(boxes, key=lambda b: b[2] * b[3])
            )
            if (
                self._last is None
                or self._roi_missed
                or not any(box_iou(b, self._last) > ADOPT_IOU for b in boxes)
            ):
                self._last = tuple(int(round(v)) for v in best)  # type: ignore[assignment]
                self._roi_missed = False
        if self._last is None and not self._searched_once:
            # the very first frame: there is no track to delay yet, so search it here (a
            # start in the worker would cost the first frame or two their face)
            self._searched_once = True
            found = self._full_search(self.face_cascade, small)
            self._last = max(found, key=lambda b: b[2] * b[3]) if found else None
            return self._last, "full"
        if self._last is None:
            worker.submit(small)  # nothing to track: keep the worker searching
            return None, "none"
        found = self._roi_or_retry(small, grey, scale)
        if not found:
            self._roi_missed = True
            worker.submit(small)
            return None, "roi"
        self._roi_missed = False
        best = self._nearest(found)
        self._last = tuple(int(round(v)) for v in best)  # type: ignore[assignment]
        self._since_full += 1
        if self._since_full >= self.cfg.full_search_every and worker.submit(small):
            self._since_full = 0
        return self._last, "roi"

    def _roi_search(self, img: np.ndarray, last: Box) -> list[Box]:
        """Faces in the ROI window around ``last`` (same pixel grid as ``img``): sizes within
        :data:`ROI_NARROW_RANGE` of the last face first, then (on a miss) the whole
        :data:`ROI_SCALE_RANGE`."""
        c = self.cfg
        wx, wy, ww, wh = roi_window(last, c.roi_margin, img.shape[:2])
        lo, hi = size_range(last[2], min_px=c.min_face_px)
        if ww < lo or wh < lo:
            return []
        roi = self.backend.upload(np.ascontiguousarray(img[wy : wy + wh, wx : wx + ww]))
        tries = [(lo, hi)]
        if ROI_NARROW_RANGE:
            narrow = size_range(last[2], factor=ROI_NARROW_RANGE, min_px=c.min_face_px)
            if narrow[0] > lo or narrow[1] < hi:
                tries.insert(0, narrow)
        found: list[Box] = []
        for a, b in tries:
            if ww < a or wh < a:
                continue
            found = self.backend.detect(
                self.face_cascade,
                roi,
                scale_factor=c.roi_scale_factor,
                min_neighbors=c.roi_min_neighbors,
                min_size=a,
                max_size=min(b, ww, wh),
            )
            if found:
                break
        return [(x + wx, y + wy, w, h) for x, y, w, h in found]

    def _nearest(self, boxes: list[Box]) -> Box:
        lx, ly = self._last[0] + self._last[2] / 2, self._last[1] + self._last[3] / 2
        return min(boxes, key=lambda b: (b[0] + b[2] / 2 - lx) ** 2 + (b[1] + b[3] / 2 - ly) ** 2)

    def _find_eyes(self, grey: np.ndarray, face: Box) -> tuple[tuple[float, float], ...]:
        if self.eye_cascade is None:
            return ()
        x, y, w, h = face
        eyes: tuple[Box, ...] = ()
        if self.roi and len(self._last_eyes) == 2:
            # ROI: each eye near where it was, relative to the face box, narrow size range
            found = []
            for rx, ry, rs in self._last_eyes:
                size = rs * w
                cx, cy = x + rx * w, y + ry * h
                m = EYE_ROI_MARGIN * size
                win = (
                    int(cx - size / 2 - m),
                    int(cy - size / 2 - m),
                    int(size + 2 * m),
                    int(size + 2 * m),
                )
                box = self._eyes_in(grey, win, *size_range(int(round(size)), min_px=8), face)
                if len(box) != 1:
                    break
                found.append(box[0])
            else:
                eyes = tuple(found)
        if not eyes:
            band = (x, y + int(EYE_BAND[0] * h), w, int((EYE_BAND[1] - EYE_BAND[0]) * h))
            lo = max(8, int(EYE_SIZE[0] * w))
            eyes = self._eyes_in(grey, band, lo, max(lo + 1, int(EYE_SIZE[1] * w)), face)
        self._last_eyes = tuple(
            ((ex + ew / 2 - x) / w, (ey + eh / 2 - y) / h, ew / w) for ex, ey, ew, eh in eyes
        )
        return tuple(_centre(b) for b in eyes)

    def _eyes_in(self, grey: np.ndarray, win: Box, lo: int, hi: int, face: Box) -> tuple[Box, ...]:
        """Eye boxes (at most one per side of the face) in window ``win`` of ``grey``."""
        wx, wy, ww, wh = win
        x0, y0 = max(0, wx), max(0, wy)
        x1, y1 = min(grey.shape[1], wx + ww), min(grey.shape[0], wy + wh)
        if x1 - x0 < lo or y1 - y0 < lo:
            return ()
        img = self.backend.upload(np.ascontiguousarray(grey[y0:y1, x0:x1]))
        boxes = self.backend.detect(
            self.eye_cascade,
            img,
            scale_factor=EYE_SCALE_FACTOR,
            min_neighbors=EYE_MIN_NEIGHBORS,
            min_size=lo,
            max_size=min(hi, x1 - x0, y1 - y0),
        )
        return pick_eyes(
            [(bx + x0, by + y0, bw, bh) for bx, by, bw, bh in boxes], face[0] + face[2] / 2
        )
