"""Command watchdog: no valid command for ``timeout_s`` → hold (both valves closed)."""

from __future__ import annotations

__all__ = ["Watchdog"]


class Watchdog:
    """Pure: time is passed in (monotonic seconds).

    Starts expired: nothing moves before the first valid command. ``trips`` counts the times it
    went from fed to expired. It expires at :attr:`deadline` exactly (``t >= deadline``), so a
    loop that waits until the deadline finds it expired when it wakes.
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: expected > 0 s, found {timeout_s!r}")
        self.timeout_s = timeout_s
        self._last: float | None = None
        self._was_expired = True
        self.trips = 0

    def feed(self, t: float) -> None:
        self._last = t
        self._was_expired = False

    @property
    def deadline(self) -> float | None:
        """When it expires, monotonic seconds; None while never fed or already expired (nothing
        to wait for)."""
        if self._last is None or self._was_expired:
            return None
        return self._last + self.timeout_s

    def expired(self, t: float) -> bool:
        exp = self._last is None or t >= self._last + self.timeout_s
        if exp and not self._was_expired:
            self.trips += 1
        self._was_expired = exp
        return exp
