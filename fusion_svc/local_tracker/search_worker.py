"""A background thread for the slow full-image face search (see :mod:`.detect`).

OpenCV releases the GIL inside ``detectMultiScale``, so a search in this thread runs beside the
tracker's per-frame work on another core and does not delay the frame being tracked.

The thread runs at a lower CPU priority than the tracker's own thread (``nice`` +
:data:`WORKER_NICE` on Linux, where a nice value is per thread): on a small machine where the
two trackers' per-frame work, their searches, central and the actuator share two cores, the
scheduler then runs a frame that is due before a search that can wait, instead of giving both
equal slices (which delayed the frames that coincided with a search: the tracker's latency
tail). A search still gets every cycle nothing more urgent wants; on a saturated machine it
takes longer (a re-detection after a loss comes later), which is the trade this makes.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Callable

import numpy as np

from .backends import Box

__all__ = ["SearchWorker", "box_iou", "WORKER_NICE"]

log = logging.getLogger(__name__)

#: how much lower the worker thread's priority is than its creator's (``nice`` steps, 0..19)
WORKER_NICE = 10


def box_iou(a: Box, b: Box) -> float:
    """Intersection over union of two (x, y, w, h) boxes (0 when either is empty)."""
    iw = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    union = a[2] * a[3] + b[2] * b[3] - iw * ih
    return iw * ih / union if union > 0 else 0.0


class SearchWorker:
    """One background thread that runs full-image face searches, one at a time.

    Parameters
    ----------
    search : the search, image → boxes (it must not share a cascade object with the caller's
        thread: an OpenCV cascade is not safe to use from two threads at once)
    nice : the thread's priority below the caller's, ``nice`` steps (0: the same); where the
        platform has no per-thread priority or refuses it, the thread runs at the caller's
        priority and :attr:`nice` is 0 (logged)

    :meth:`submit` hands over an image if the worker is idle (else it is refused: a search
    still running is newer than none); :meth:`take` returns the boxes of the last finished
    search once (None: none finished since the last take; ``[]``: it found nothing). A search
    that raises counts in :attr:`errors` and returns ``[]``; the thread goes on.

    Attributes
    ----------
    nice : the priority steps the thread actually runs below the caller (set once it started)
    native_id : the thread's kernel id (None until it started)
    """

    def __init__(
        self, search: Callable[[np.ndarray], list[Box]], *, nice: int = WORKER_NICE
    ) -> None:
        if not (isinstance(nice, int) and 0 <= nice <= 19):
            raise ValueError(f"nice: expected an integer 0..19, found {nice!r}")
        self._search = search
        self._want_nice = nice
        self.nice = 0
        self.native_id: int | None = None
        self._started = threading.Event()
        self._cv = threading.Condition()
        self._job: np.ndarray | None = None
        self._result: list[Box] | None = None
        self._busy = False
        self._closed = False
        self.searches = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="face-search", daemon=True)
        self._thread.start()
        self._started.wait(2.0)

    @property
    def busy(self) -> bool:
        return self._busy

    def cpu_time(self) -> float:
        """CPU time the thread has used so far, s (while it runs; 0.0 where the platform has
        no per-thread clock)."""
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(self._thread.ident))  # type: ignore[arg-type]
        except (AttributeError, OSError, TypeError):
            return 0.0

    def submit(self, img: np.ndarray) -> bool:
        """Start a search on ``img`` (not copied: the caller must not change it); False if busy."""
        with self._cv:
            if self._busy or self._closed:
                return False
            self._job, self._busy = img, True
            self._cv.notify_all()
        return True

    def take(self) -> list[Box] | None:
        with self._cv:
            r, self._result = self._result, None
        return r

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until no search runs (tests and benchmarks); True if idle."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._busy, timeout)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=2.0)

    def _lower_priority(self) -> None:
        """Run this thread ``nice`` steps below its creator (Linux: ``setpriority`` on the
        thread id changes that thread only)."""
        self.native_id = threading.get_native_id()
        if not self._want_nice:
            return
        try:
            base = os.getpriority(os.PRIO_PROCESS, self.native_id)
            os.setpriority(os.PRIO_PROCESS, self.native_id, min(19, base + self._want_nice))
            self.nice = os.getpriority(os.PRIO_PROCESS, self.native_id) - base
        except (OSError, AttributeError) as exc:  # no per-thread priority here: run as is
            log.warning("background face search: priority not lowered (%s)", exc)

    def _run(self) -> None:
        self._lower_priority()
        self._started.set()
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._job is not None or self._closed)
                if self._closed:
                    return
                img, self._job = self._job, None
            try:
                boxes = list(self._search(img))
            except Exception as exc:  # noqa: BLE001 - one failed search must not end the thread
                boxes = []
                self.errors += 1
                log.warning("background face search failed (%d so far): %s", self.errors, exc)
            with self._cv:
                self._result, self._busy = boxes, False
                self.searches += 1
                self._cv.notify_all()
