"""One pacing policy for the sources that set their own pace (sim, replay, depth log).

A :class:`Pacer` keeps absolute monotonic deadlines: frame ``k`` is due at

.. math:: T_k = T_{k-1} + Δ_k,\\qquad T_0 = \\text{the first call}

with ``Δ_k`` the nominal period ``1/rate`` (the simulator, ``--rate``) or the recorded interval
before frame ``k`` (a replay), so the work between frames does not make the schedule drift.
:meth:`Pacer.wait` sleeps until ``T_k`` and returns the time it woke: the time the frame is
delivered, which every source stamps as the frame's ``t_capture``. Stamping the nominal
``T_k`` instead would hand a lagging loop frames "captured" in the past, and the filters
(local and central) would run behind real time.

When the caller is more than one period late for ``T_k`` (the loop stalled), the schedule
restarts from now: the frame is delivered at once and stamped now, the next one is due one
interval later (no burst of catch-up frames). The missed deadlines are counted in
:attr:`Pacer.skipped`; a live source (the simulator) renders no frame for them, a recording
(replay, depth log) still delivers every frame, later.
"""

from __future__ import annotations

import math
import time
from typing import Callable

__all__ = ["Pacer"]


class Pacer:
    """Absolute-deadline pacing (see the module notes).

    Parameters
    ----------
    rate_hz : nominal rate, Hz (> 0): the default interval, and one period is the lateness
        after which the schedule restarts
    clock, sleep : monotonic time source and sleep, s (injectable for tests)

    Attributes
    ----------
    skipped : deadlines missed because the caller was late by more than one period
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: expected a finite rate > 0 Hz, found {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self._clock, self._sleep = clock, sleep
        self._due: float | None = None  # the previous frame's deadline
        self.skipped = 0

    def wait(self, interval_s: float | None = None) -> float:
        """Sleep until the next deadline, ``interval_s`` (s, default one period) after the
        previous one; returns the monotonic time of delivery, s.

        Raises
        ------
        ValueError
            ``interval_s`` is negative or not finite.
        """
        dt = self.period if interval_s is None else interval_s
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"interval_s: expected a finite interval >= 0 s, found {interval_s!r}")
        now = self._clock()
        due = now if self._due is None else self._due + dt
        if now - due > self.period:
            self.skipped += int((now - due) / self.period)
            due = now
        if due > now:
            self._sleep(due - now)
            now = self._clock()
        self._due = due
        return now
