"""The per-tick χ² test on the two local tracks, kept for comparison in ``bench fusion``.

Central's disagreement tests are :mod:`fusion_svc.central.gate.cusum` and
:mod:`~fusion_svc.central.gate.window`; this earlier test runs only here, beside them (the
``chi2-tracks`` row of the disagreement section), with the Bar-Shalom–Campo fuser's carried
cross-covariance for the covariance of the tracks' difference.
"""

from __future__ import annotations

import math

import numpy as np

from ..central.fusion.bar_shalom_campo import BarShalomCampoFuser
from ..central.gate.base import Disagreement
from ..config import SENSORS
from ..wire import TrackFrame
from .scenarios import Q

__all__ = ["Chi2TrackTest", "TrackChi2", "track_pair"]

#: two tracks at a common time and their cross-covariance: ((x₁, P₁), (x₂, P₂), P₁₂)
TrackPair = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], np.ndarray]


def track_pair(fuser: BarShalomCampoFuser, t: float) -> TrackPair | None:
    """The two local tracks predicted to ``t`` (s), sorted by sensor name, with the fuser's
    carried cross-covariance; None unless both cameras have a track."""
    tr = fuser.tracks(t, SENSORS)
    if len(tr) != 2:
        return None
    (_, x1, P1), (_, x2, P2) = tr
    return (x1, P1), (x2, P2), fuser.cross.at(t)


class Chi2TrackTest:
    """χ² test on the difference of the two tracks, with a learnt covariance scale.

    With ``Δ = x₁ − x₂`` (depth mm, rate mm/s) and its covariance from the tracks' own,
    ``T = P₁ + P₂ − P₁₂ − P₁₂ᵀ`` (``P₁₂`` the carried cross-covariance), each tick (the
    track-to-track association test of Bar-Shalom, 2 dof)::

        s = Δ̄ᵀ (c·T)⁻¹ Δ̄  >  χ²₂(1 − α)   →  flag (beam hold)

    ``Δ̄`` is the mean of the last ``window`` ticks (1: the tick itself; the tracks are
    already smoothed, a longer window adds delay). The rate component matters: a camera that
    suddenly reads long makes its filter see a motion, so the rates disagree before the
    depths have. ``c`` is the covariance consistency scale: the trackers' declared ``R`` is
    several times the cameras' real noise, so ``T`` alone is far too large to see a small
    bias. ``c`` is learnt as the mean of ``Δ̄ᵀ T⁻¹ Δ̄ / dof`` (1 when the covariances are
    right) over the last ``history`` unflagged ticks, clipped to ``[c_min, 1]`` (never less
    sensitive than the declared covariances); a tick enters the history only ``guard`` ticks
    later and only if no flag was raised meanwhile, so the onset of a bias is not learnt
    before it can raise the flag. The test is against 0, so a bias present from the start is
    flagged too (the flag stops learning). Until ``min_history`` ticks are known, ``c = 1``.
    (The mean, not the median: ``Δ`` is strongly correlated in time, and the median of a
    correlated χ² series over a window is badly biased low.)

    Once raised, the flag stays until ``s`` has been below ``χ²₂(0.9)`` for ``release``
    ticks in a row (hysteresis: a lasting bias keeps the beam held).

    Parameters
    ----------
    window : int, ticks averaged (≥ 1)
    alpha : float, false-alarm probability of one test
    history, min_history, guard : int, ticks (kept / needed / delay before learning)
    c_min : float, the smallest scale
    release : int, ticks below the release level before the flag drops
    dof : int, the dimension of the track state (2: depth and rate)
    """

    def __init__(
        self,
        *,
        window: int = 1,
        alpha: float = 1e-4,
        history: int = 2000,
        min_history: int = 100,
        guard: int = 40,
        c_min: float = 0.05,
        release: int = 10,
        dof: int = 2,
    ) -> None:
        from scipy.stats import chi2

        if window < 1:
            raise ValueError(f"window: expected >= 1 tick, found {window!r}")
        if not 0 < alpha < 1:
            raise ValueError(f"alpha: expected 0 < alpha < 1, found {alpha!r}")
        if not 1 <= min_history <= history:
            raise ValueError(
                f"min_history: expected 1 <= min_history <= history, found "
                f"{min_history!r} (history {history!r})"
            )
        self.window = int(window)
        self.dof = int(dof)
        self.threshold = float(chi2.ppf(1.0 - alpha, dof))
        self.release_level = float(chi2.ppf(0.9, dof))
        self.history, self.min_history, self.guard = int(history), int(min_history), int(guard)
        self.c_min = float(c_min)
        self.release = int(release)
        self.flagged = False
        self._below = 0
        self._d: list[np.ndarray] = []
        self._pending: list[float] = []
        self._q: list[float] = []

    def reset(self) -> None:
        """Forget the window and the flag (a sensor left the fusion); the scale is kept."""
        self._d.clear()
        self._pending.clear()
        self.flagged = False
        self._below = 0

    @property
    def scale(self) -> float:
        """``c``: the learnt covariance consistency scale."""
        if len(self._q) < self.min_history:
            return 1.0
        return min(1.0, max(self.c_min, float(np.mean(self._q)) / self.dof))

    def update(self, x1: np.ndarray, x2: np.ndarray, T: np.ndarray) -> Disagreement:
        """Add one tick's tracks ``x1``, ``x2`` (``dof``,) and the covariance ``T`` of their
        difference (``dof``, ``dof``)."""
        d = np.asarray(x1, dtype=float) - np.asarray(x2, dtype=float)
        T = np.asarray(T, dtype=float)
        if d.shape != (self.dof,) or T.shape != (self.dof, self.dof):
            raise ValueError(
                f"x1 − x2, T: expected shapes ({self.dof},), ({self.dof}, "
                f"{self.dof}), found {d.shape}, {T.shape}"
            )
        self._d.append(d)
        del self._d[: -self.window]
        mean = np.mean(self._d, axis=0)
        q = float(mean @ np.linalg.solve(T + 1e-9 * np.eye(self.dof), mean))
        stat = q / self.scale
        if stat > self.threshold:
            self.flagged = True
            self._below = 0
            self._pending.clear()
        elif self.flagged:
            self._below = self._below + 1 if stat < self.release_level else 0
            if self._below >= self.release:
                self.flagged = False
        if not self.flagged and len(self._d) == self.window:
            self._pending.append(q)
            if len(self._pending) > self.guard:
                self._q.append(self._pending.pop(0))
                del self._q[: -self.history]
        return Disagreement(stat, self.threshold, self.flagged, math.nan)


class TrackChi2:
    """:class:`Chi2TrackTest` on the two local tracks predicted to the tick, their
    difference's covariance ``P₁ + P₂ − P₁₂ − P₁₂ᵀ`` from the Bar-Shalom–Campo fuser's carried
    cross-covariance; a :class:`~fusion_svc.central.gate.base.DisagreementTest`.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, the trackers' acceleration variance (default: the bench's)
    """

    name = "chi2-tracks"
    label = "χ²"

    def __init__(self, *, sigma_a2: float = Q) -> None:
        self.fuser = BarShalomCampoFuser(sigma_a2=sigma_a2)
        self.test = Chi2TrackTest()
        self.a, self.b = sorted(SENSORS)

    def add(self, frame: TrackFrame) -> None:
        self.fuser.add(frame)

    def reset(self) -> None:
        self.test.reset()

    def update(self, t: float) -> Disagreement:
        pair = track_pair(self.fuser, t)
        if pair is None:
            return Disagreement(0.0, self.test.threshold, self.test.flagged, math.nan)
        (x1, P1), (x2, P2), P12 = pair
        return self.test.update(x1, x2, P1 + P2 - P12 - P12.T)
