"""Backend fault episodes: valves to safe, retries with a growing delay, one log line each way.

Pure (time passed in, monotonic seconds). The actuator loop calls :meth:`FaultEpisode.report`
with the backend's fault after each call on it; while an episode lasts the loop drives the
valves to safe and retries (drives them again, which is what reconnects a myRIO link) at
:attr:`FaultEpisode.retry_at`, the delay doubling from ``first_s`` up to ``max_s``
(Supervisor's backoff). An episode is logged once when it starts and once when it ends, so a
link that stays down does not flood the log.
"""

from __future__ import annotations

import logging
import math

__all__ = ["FaultEpisode"]

log = logging.getLogger(__name__)


class FaultEpisode:
    """The current backend fault, if any.

    Attributes
    ----------
    reason : str or None, the fault (None: no episode)
    since : float or None, s, when the episode began
    retries : int, retries in this episode;  episodes : int, episodes so far
    retry_at : float, s, when the next retry is due (``inf`` with no episode)
    """

    def __init__(self, *, first_s: float = 0.05, max_s: float = 2.0) -> None:
        if not 0 < first_s <= max_s:
            raise ValueError(
                f"FaultEpisode: expected 0 < first_s <= max_s, found {first_s!r}, {max_s!r}"
            )
        self.first_s, self.max_s = first_s, max_s
        self.reason: str | None = None
        self.since: float | None = None
        self.retries = 0
        self.episodes = 0
        self.retry_at = math.inf
        self._delay = first_s

    @property
    def active(self) -> bool:
        return self.reason is not None

    def report(self, fault: str | None, now: float) -> bool:
        """Note the backend's fault at ``now``; returns whether an episode is on."""
        if fault is None:
            if self.reason is not None:
                log.warning(
                    "valve backend recovered after %.2f s and %d retries (%s)",
                    now - (self.since or now),
                    self.retries,
                    self.reason,
                )
                self.reason, self.since, self.retry_at = None, None, math.inf
            return False
        if self.reason is None:
            self.reason, self.since, self.retries = fault, now, 0
            self.episodes += 1
            self._delay = self.first_s
            self.retry_at = now + self._delay
            log.error(
                "valve backend fault: %s; valves to safe, state fault, retrying with backoff",
                fault,
            )
        else:
            self.reason = fault  # the latest words, not a new episode
        return True

    def due(self, now: float) -> bool:
        """Whether a retry is due at ``now``; if so it is counted and the next one scheduled."""
        if self.reason is None or now < self.retry_at:
            return False
        self.retries += 1
        self._delay = min(self._delay * 2.0, self.max_s)
        self.retry_at = now + self._delay
        return True
