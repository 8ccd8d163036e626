"""A monotonic clock for pacing tests: time advances only when slept on."""

from __future__ import annotations


class FakeClock:
    """Call it for the time (s); ``sleep(dt)`` records ``dt`` and advances the time."""

    def __init__(self, t0: float = 100.0) -> None:
        self.t = t0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt
