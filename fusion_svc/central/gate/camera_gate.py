"""Which cameras the fusion may use at a tick: the disagreement test, the shifted camera and
the camera rejoining after an absence.

A camera the disagreement test names as shifted leaves the fusion (the other carries on) and
the beam stays held (:class:`ShiftedCamera`); :class:`CameraGate` runs the test on two
healthy cameras and resets it otherwise. A camera that comes back while the other carries the
loop (a restarted tracker) waits out its warm-up drift before it rejoins the fusion and the
test (:data:`REJOIN_S`). Pure: the test's results and the time come in.
"""

from __future__ import annotations

from .base import Disagreement, DisagreementTest

__all__ = ["REJOIN_S", "ShiftedCamera", "CameraGate"]

#: how long a camera that returns while the other carries the loop stays out of the fusion and
#: of the disagreement test, s. A restarted Kinect drifts while it warms up (the simulated
#: testbed models the real cameras' drift over the first ~30 s: ``sim.warmup_drift_mm``
#: decaying with ``sim.warmup_tau_s`` = 10 s, down to 5 % of it after 30 s); the tracker's own
#: ``warming_up`` state (``tracker.warmup_s``, 1 s) covers the filter's start, not that drift.
#: Compared with the other camera during it, the drift tripped the CUSUM test and held the beam
#: for "cameras disagree" right after every tracker restart.
REJOIN_S = 30.0


class ShiftedCamera:
    """The camera the disagreement test found shifted, remembered until the cameras agree.

    A camera the test names leaves the fusion (the other carries on) and the beam stays held.
    It stays out while the other camera is gone too — the test cannot run on one camera, so
    then no camera is trusted and the loop holds — and until both are healthy again and the
    test has been quiet for ``clear_s``: long enough for the difference test to find a bias
    that is still there.

    Parameters
    ----------
    clear_s : float, s, how long the cameras must agree before the named one is trusted again
    """

    def __init__(self, *, clear_s: float = 5.0) -> None:
        if not clear_s >= 0:
            raise ValueError(f"clear_s: expected >= 0 s, found {clear_s!r}")
        self.clear_s = float(clear_s)
        self.name: str | None = None
        self._agree_since: float | None = None

    def update(self, t: float, result: Disagreement | None) -> None:
        """Take one tick's disagreement result (None when the test could not run: fewer than
        two healthy cameras)."""
        if result is not None and result.flagged and result.suspect:
            self.name, self._agree_since = result.suspect, None
        elif self.name is not None:
            if result is None or result.flagged:
                self._agree_since = None
            else:
                if self._agree_since is None:
                    self._agree_since = t
                if t - self._agree_since >= self.clear_s:
                    self.name, self._agree_since = None, None

    def trusted(self, healthy: tuple[str, ...]) -> tuple[str, ...]:
        """The healthy sensors less the shifted one (possibly none)."""
        return tuple(s for s in healthy if s != self.name)


class CameraGate:
    """The cameras the fusion may use at one tick: the disagreement test, the shifted camera
    and the rejoining one.

    Each tick:

    1. **Rejoining.** A camera that was healthy before, left (its tracker restarted, or it
       was silent or lost past the sensor timeout) and is healthy again while another camera
       is trusted, rejoins only ``rejoin_s`` later: until then it is left out of the test and
       the fusion, and the other camera carries the loop (as it did while the camera was
       away; the beam is not held for it). It rejoins at once when no other camera is left to
       carry the loop (then the set is as at a start, when both cameras join together).
    2. **The test.** With two usable cameras the test runs; with fewer it cannot, and starts
       afresh (``test.reset()``), and the :class:`ShiftedCamera` hears None (so agreement seen
       before an outage does not count after it).
    3. The trusted cameras are the usable ones less the shifted one.

    Parameters
    ----------
    test : the disagreement test, or None (no test: every healthy camera is trusted)
    clear_s : float, s, see :class:`ShiftedCamera`
    rejoin_s : float, s, how long a returning camera waits (0: it rejoins at once)
    """

    def __init__(
        self,
        test: DisagreementTest | None = None,
        *,
        clear_s: float = 5.0,
        rejoin_s: float = REJOIN_S,
    ) -> None:
        if not rejoin_s >= 0:
            raise ValueError(f"rejoin_s: expected >= 0 s, found {rejoin_s!r}")
        self.test = test
        self.shifted = ShiftedCamera(clear_s=clear_s)
        self.rejoin_s = float(rejoin_s)
        #: sensor → the time (s) its wait ends
        self.rejoining: dict[str, float] = {}
        self._seen: set[str] = set()  # healthy at some tick
        self._healthy: tuple[str, ...] = ()  # at the last tick
        self._trusted: tuple[str, ...] = ()  # at the last tick

    def _rejoins(self, t: float, healthy: tuple[str, ...]) -> None:
        for s in healthy:
            back = s in self._seen and s not in self._healthy
            if back and self.rejoin_s > 0 and any(o != s for o in self._trusted):
                self.rejoining[s] = t + self.rejoin_s
        for s, until in list(self.rejoining.items()):
            others = [o for o in healthy if o != s and o not in self.rejoining]
            if s not in healthy or t >= until or not self.shifted.trusted(tuple(others)):
                del self.rejoining[s]  # gone again, waited enough, or needed now
        self._seen.update(healthy)
        self._healthy = healthy

    def update(
        self, t: float, healthy: tuple[str, ...]
    ) -> tuple[Disagreement | None, tuple[str, ...]]:
        """``(result, trusted)`` at time ``t`` (s): the test's result (None when it did not
        run) and the healthy sensors the fusion may use."""
        self._rejoins(t, healthy)
        usable = tuple(s for s in healthy if s not in self.rejoining)
        result = None
        if self.test is not None:
            if len(usable) == 2:
                result = self.test.update(t)
            else:
                self.test.reset()
        self.shifted.update(t, result)
        self._trusted = self.shifted.trusted(usable)
        return result, self._trusted
