"""The interface every camera-disagreement test offers central, and its one result type.

A test is handed each track frame (:meth:`DisagreementTest.add`), is asked once per control
tick whether the two cameras disagree (:meth:`DisagreementTest.update`), and is told when it
cannot run because fewer than two cameras are healthy (:meth:`DisagreementTest.reset`).
Central's tests: :class:`~.cusum.CusumDisagreement` (white camera noise; it can name the
shifted camera) and :class:`~.window.WindowDisagreement` (cameras with slow errors).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from ...wire import TrackFrame

__all__ = ["Disagreement", "DisagreementTest"]


@dataclass(frozen=True, slots=True)
class Disagreement:
    """One tick of a disagreement test.

    statistic : float, the test's statistic (its units: the test's; nan while it cannot
        compare the cameras yet)
    threshold : float, the level ``statistic`` is compared with
    flagged : bool, the flag (the beam is held while it is up)
    diff_mm : float, mm, a smoothed difference ``z_a − z_b`` for messages (nan before any, or
        while the cameras cannot be compared yet)
    fast_statistic : float or None, the largest cross-test statistic (nats); None when the
        test has no cross test
    suspect : the camera the test named as shifted while the flag is up, else None
    """

    statistic: float
    threshold: float
    flagged: bool
    diff_mm: float
    fast_statistic: float | None = None
    suspect: str | None = None


class DisagreementTest(Protocol):
    """A camera-disagreement test as central's core drives it.

    Attributes
    ----------
    name : str, what the status file calls the test (``disagreement_test``)
    label : str, what the beam-hold reason calls its statistic
    a, b : str, the two sensors; differences are ``a − b``
    """

    name: str
    label: str
    a: str
    b: str

    def add(self, frame: TrackFrame) -> None:
        """Take one track frame (arrival order)."""

    def update(self, t: float) -> Disagreement:
        """The test at control instant ``t`` (s), both cameras healthy."""

    def reset(self) -> None:
        """Fewer than two cameras are healthy: the test cannot run this tick."""
