"""Which cameras the fusion may use at a tick: the disagreement test and the shifted camera.

A camera the disagreement test names as shifted leaves the fusion (the other carries on) and
the beam stays held (:class:`ShiftedCamera`); :class:`CameraGate` runs the test on two
healthy cameras and resets it otherwise. Pure: the test's results and the time come in.
"""

from __future__ import annotations

from .base import Disagreement, DisagreementTest

__all__ = ["ShiftedCamera", "CameraGate"]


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
    """The cameras the fusion may use at one tick: the disagreement test and the shifted camera.

    Each tick: with two healthy cameras the test runs; with fewer it cannot, and starts afresh
    (``test.reset()``), and the :class:`ShiftedCamera` hears None (so agreement seen before an
    outage does not count after it). The trusted cameras are the healthy ones less the
    shifted one.

    Parameters
    ----------
    test : the disagreement test, or None (no test: every healthy camera is trusted)
    clear_s : float, s, see :class:`ShiftedCamera`
    """

    def __init__(self, test: DisagreementTest | None = None, *, clear_s: float = 5.0) -> None:
        self.test = test
        self.shifted = ShiftedCamera(clear_s=clear_s)

    def update(
        self, t: float, healthy: tuple[str, ...]
    ) -> tuple[Disagreement | None, tuple[str, ...]]:
        """``(result, trusted)`` at time ``t`` (s): the test's result (None when it did not
        run) and the healthy sensors the fusion may use."""
        result = None
        if self.test is not None:
            if len(healthy) == 2:
                result = self.test.update(t)
            else:
                self.test.reset()
        self.shifted.update(t, result)
        return result, self.shifted.trusted(healthy)
