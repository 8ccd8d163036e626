"""When a due control tick may run: the rule of ``central.align_wait_s``, pure.

Central's tick ``k`` is due at ``t0 + k·Ts``; it may wait up to ``align_wait_s`` for camera
frames so that its command goes out on fresh ones (``central/loop.py``; the bench's closed
loop, ``bench/closed_loop.py``, applies the same rule to its simulated frames). This module
keeps, per camera, when its last frame arrived, when its tracker wrote it, and its mean frame
interval, and answers whether the tick may run now (:meth:`FrameClock.ready`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["FrameClock"]


class FrameClock:
    """The cameras' frame arrivals, for the tick's wait (times: monotonic s).

    Parameters
    ----------
    sensors : the camera names
    ts_s : the control period, s: a camera is *sending* while its last frame is younger
        than two periods
    """

    #: the frame interval a camera is assumed to have before its frames say otherwise, s
    DEFAULT_INTERVAL_S = 1 / 30

    def __init__(self, sensors: Iterable[str], ts_s: float) -> None:
        self.ts = ts_s
        self.arrived = {s: -math.inf for s in sensors}  # when its last frame came in
        self.sent_at = {s: -math.inf for s in self.arrived}  # when its tracker wrote it
        self.interval = {s: self.DEFAULT_INTERVAL_S for s in self.arrived}  # mean, s

    def arrive(self, sensor: str, now: float, t_send: float) -> None:
        """Camera ``sensor``'s frame, written at ``t_send``, came in at ``now``."""
        gap = now - self.arrived[sensor]
        if 0.005 <= gap <= 0.2:  # a camera's period, smoothed (not the bursts, not outages)
            self.interval[sensor] += 0.1 * (gap - self.interval[sensor])
        self.arrived[sensor] = now
        self.sent_at[sensor] = t_send

    def ready(self, due: float, now: float, until: float) -> float | None:
        """When the tick due at ``due`` could have run (None: wait on, up to ``until``).

        The tick runs on the newest frames, and the oldest of the frames it fuses is what
        its command's age is. So once a frame is in since ``due``, it runs now unless another
        sending camera is expected, from its own frame interval, before ``until`` with a
        frame that would leave the oldest frame younger than now (cameras in the same phase:
        on the first frame of a pair the other camera's newest is a whole period old; waiting
        for it makes the fused frames a pair). The time returned is ``due`` or the last of
        the new frames' ``t_send``, whichever is later."""
        sending = [s for s, t in self.arrived.items() if now - t <= 2 * self.ts]
        fresh = [s for s in sending if self.arrived[s] >= due]
        if not fresh:
            return None
        oldest_now = min(self.arrived[s] for s in sending)
        for s in sending:
            nxt = self.arrived[s] + self.interval[s]
            if now < nxt <= until:  # s's next frame comes in the wait: better then?
                then = min(nxt if x == s else self.arrived[x] for x in sending)
                if nxt - then < now - oldest_now:
                    return None
        return max(due, *(self.sent_at[s] for s in fresh))
