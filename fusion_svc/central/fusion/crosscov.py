"""Cross-covariance of two local Kalman tracks, carried recursively from their gains.

Both trackers run the same constant-velocity model (:mod:`fusion_svc.motion`) on the same
head, so their estimation errors ``e_a``, ``e_b`` share the process noise and are correlated:
``P_ab = E[e_a e_bᵀ] ≠ 0``. Along the merged, time-ordered sequence of the two trackers'
frames (each frame one predict, and one update when its gain ``K`` is not None), with
``F = F(Δt)``, ``Q = Q(Δt)`` from the previous event and ``H = [1 0]`` (Bar-Shalom & Campo,
1986, extended to asynchronous updates)::

    propagate  P_ab ← F P_ab Fᵀ + Q            (both errors carry the same process noise)
    update a   P_ab ← (I − K_a H) P_ab          (a's measurement noise is independent of b)
    update b   P_ab ← P_ab (I − K_b H)ᵀ

The recursion starts at 0 when the later of the two trackers sends its first frame (its
initial error is independent of the other's), and restarts at 0 when a tracker restarts
(``seq`` goes back or ``src`` changes). Frames arriving out of time order across the two
sensors are inserted in time order: the events of the last ``window_s`` seconds are kept and
replayed from a checkpoint, older ones are folded into it. A frame older than the checkpoint
cannot be inserted; its gain is skipped and counted in :attr:`CrossCovariance.skipped`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from ... import motion
from ...wire import TrackFrame

__all__ = ["CrossCovariance", "propagate", "update_left", "update_right"]

_I = np.eye(2)


def propagate(P_ab: np.ndarray, dt: float, sigma_a2: float) -> np.ndarray:
    """``F P_ab Fᵀ + Q`` over ``dt`` seconds (``dt`` ≥ 0)."""
    F = motion.transition(dt)
    return F @ P_ab @ F.T + motion.process_noise(dt, sigma_a2)


def update_left(P_ab: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Track a was updated with gain ``K`` (2,): ``(I − K H) P_ab``."""
    return (_I - np.outer(K, motion.H[0])) @ P_ab


def update_right(P_ab: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Track b was updated with gain ``K`` (2,): ``P_ab (I − K H)ᵀ``."""
    return P_ab @ (_I - np.outer(K, motion.H[0])).T


@dataclass(frozen=True, slots=True)
class _Event:
    t: float
    n: int  # arrival number: a stable tie-break
    side: int  # 0: sensor a, 1: sensor b
    K: np.ndarray | None


class CrossCovariance:
    """``P_ab(t)`` for the tracks of sensors ``a`` and ``b`` (module docstring).

    Parameters
    ----------
    a, b : the two sensor names (``P_ab = E[e_a e_bᵀ]``)
    sigma_a2 : float, mm²/s⁴, the trackers' acceleration variance
    window_s : float, s, how far back frames may arrive out of order and still be inserted
    """

    def __init__(self, a: str, b: str, *, sigma_a2: float, window_s: float = 0.5) -> None:
        self.sides = {a: 0, b: 1}
        self.sigma_a2 = float(sigma_a2)
        self.window_s = float(window_s)
        self.skipped = 0
        self.restarts = 0
        self._n = 0
        self._events: list[_Event] = []
        self._keys: list[tuple[float, int]] = []
        self._t_c: float | None = None  # checkpoint time; None: not both trackers yet
        self._t_origin = -np.inf  # where the recursion started (P_ab = 0)
        self._P_c = np.zeros((2, 2))
        self._start: list[float | None] = [None, None]
        self._last: list[tuple[str, int] | None] = [None, None]

    def add(self, frame: TrackFrame) -> None:
        """Take one accepted frame (newer than the last one of its sensor)."""
        side = self.sides.get(frame.sensor)
        if side is None:
            return
        last = self._last[side]
        self._last[side] = (frame.src, frame.seq)
        if last is not None and (frame.src != last[0] or frame.seq < last[1]):
            self.restarts += 1
            self._restart(frame.t_capture, side)
            return
        if self._start[side] is None:
            self._restart(frame.t_capture, side)
            return
        if self._t_c is None:
            return
        if frame.t_capture < self._t_c:
            if frame.t_capture >= self._t_origin:  # folded already: its gain is lost
                self.skipped += 1
            return  # else: before the later tracker's start, nothing to carry
        self._n += 1
        ev = _Event(
            frame.t_capture,
            self._n,
            side,
            None if frame.K is None else np.array(frame.K, dtype=float),
        )
        i = bisect.bisect(self._keys, (ev.t, ev.n))
        self._keys.insert(i, (ev.t, ev.n))
        self._events.insert(i, ev)
        self._fold(self._keys[-1][0] - self.window_s)

    def _restart(self, t: float, side: int) -> None:
        """Sensor ``side`` (re)starts at ``t``: its error is independent of the other's, so
        ``P_ab = 0`` at the later of the two start times."""
        self._start[side] = t
        self._events.clear()
        self._keys.clear()
        self._P_c = np.zeros((2, 2))
        other = self._start[1 - side]
        self._t_c = None if other is None else max(t, other)
        self._t_origin = -np.inf if self._t_c is None else self._t_c

    def _apply(self, P: np.ndarray, t_from: float, ev: _Event) -> np.ndarray:
        P = propagate(P, max(0.0, ev.t - t_from), self.sigma_a2)
        if ev.K is not None:
            P = update_left(P, ev.K) if ev.side == 0 else update_right(P, ev.K)
        return P

    def _fold(self, t_keep: float) -> None:
        while self._events and self._events[0].t < t_keep and self._t_c is not None:
            ev = self._events.pop(0)
            self._keys.pop(0)
            self._P_c = self._apply(self._P_c, self._t_c, ev)
            self._t_c = max(self._t_c, ev.t)

    def at(self, t: float) -> np.ndarray:
        """``P_ab`` with both tracks predicted to ``t`` (s); zeros until both have started."""
        if self._t_c is None:
            return np.zeros((2, 2))
        P, tau = self._P_c, self._t_c
        for ev in self._events:
            P = self._apply(P, tau, ev)
            tau = max(tau, ev.t)
        return propagate(P, max(0.0, t - tau), self.sigma_a2)
