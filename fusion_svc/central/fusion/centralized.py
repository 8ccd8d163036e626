"""``centralized``: one Kalman filter in central on the raw camera measurements.

Each track frame carries the raw depth ``z_i`` (mm, None when the tracker had no measurement)
and the variance ``R_i`` its tracker used. Central runs the trackers' own constant-velocity
filter (:mod:`fusion_svc.motion`, σ_a²) on all of them in capture-time order::

    predict   x ← F(Δt) x,   P ← F P Fᵀ + Q(Δt)
    update    S = H P Hᵀ + R_i,   K = P Hᵀ / S,   x ← x + K (z_i − H x),   P ← (I − K H) P

This is the optimum (for that model) the track-to-track methods are judged against. The filter
starts from the first track frame that has a measurement (its ``x``, ``P``). Measurements of
the last ``window_s`` seconds are kept in time order and replayed from a checkpoint at each
estimate, so a frame that arrives late (behind the other camera's) is still applied at its own
capture time, and only the sensors the safety gate passes are used; older measurements are
folded into the checkpoint with the sensors passed last. A measurement older than the
checkpoint is skipped and counted (:attr:`CentralizedFuser.skipped`).
"""

from __future__ import annotations

import bisect
from typing import Any, Collection

import numpy as np

from ... import motion
from ...wire import TrackFrame
from .base import FusedEstimate, TrackFuser, frame_state

__all__ = ["CentralizedFuser", "kf_update"]


def kf_update(x: np.ndarray, P: np.ndarray, z: float, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Scalar-depth Kalman update (Joseph form, so ``P`` stays symmetric positive definite)."""
    H = motion.H
    S = float((H @ P @ H.T).item()) + R
    K = (P @ H.T)[:, 0] / S
    x = x + K * (z - float((H @ x).item()))
    IKH = np.eye(2) - np.outer(K, H[0])
    return x, IKH @ P @ IKH.T + R * np.outer(K, K)


class CentralizedFuser(TrackFuser):
    """One KF on the raw ``z_i``; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the motion model
    window_s : float, s, how long measurements stay re-orderable
    """

    def __init__(self, *, sigma_a2: float, window_s: float = 0.5) -> None:
        super().__init__(sigma_a2=sigma_a2)
        self.window_s = float(window_s)
        self.skipped = 0
        self._ckpt: Any = None  # the filter state at the checkpoint (see _initial)
        self._events: list[tuple[float, int, str, float, float]] = []  # (t, n, sensor, z, R)
        self._n = 0
        self._fold_sensors: frozenset[str] | None = None

    # --- the steps a variant overrides (state: whatever _initial returns) ---------------
    def _initial(self, frame: TrackFrame) -> tuple[float, np.ndarray, np.ndarray]:
        """The filter state started from the first frame with a measurement."""
        x, P = frame_state(frame)
        return frame.t_capture, x, P

    def _measurement(self, frame: TrackFrame) -> tuple[float, float] | None:
        """``(z, R)`` of a frame for the filter (mm, mm²), or None to skip it."""
        return None if frame.z is None else (float(frame.z), float(frame.R))

    def _step(
        self,
        state: tuple[float, np.ndarray, np.ndarray],
        te: float,
        sensor: str,
        z: float,
        R: float,
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """Predict ``state`` to ``te`` and update it with ``z`` (variance ``R``)."""
        t, x, P = state
        x, P = motion.predict(x, P, max(0.0, te - t), self.sigma_a2)
        x, P = kf_update(x, P, z, R)
        return max(t, te), x, P

    def _output(
        self, state: tuple[float, np.ndarray, np.ndarray], t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(x, P)`` of ``state`` predicted to the control instant ``t``."""
        t_k, x, P = state
        return motion.predict(x, P, max(0.0, t - t_k), self.sigma_a2)

    @staticmethod
    def _time(state) -> float:
        return state[0]

    # --- the time-ordered replay window -------------------------------------------------
    def add(self, frame: TrackFrame) -> None:
        if not self._store.add(frame):
            return
        self._accepted(frame)
        m = self._measurement(frame)
        if m is None:
            return
        if self._ckpt is None:
            self._ckpt = self._initial(frame)
            return
        if frame.t_capture < self._time(self._ckpt):
            self.skipped += 1
            return
        self._n += 1
        bisect.insort(self._events, (frame.t_capture, self._n, frame.sensor, *m))
        self._fold(self._events[-1][0] - self.window_s)

    def _run(
        self,
        state,
        events: list[tuple[float, int, str, float, float]],
        sensors: frozenset[str] | None,
    ):
        for te, _, s, z, R in events:
            if sensors is not None and s not in sensors:
                continue
            state = self._step(state, te, s, z, R)
        return state

    def _fold(self, t_keep: float) -> None:
        n = bisect.bisect_left(self._events, (t_keep,))
        if n and self._ckpt is not None:
            self._ckpt = self._run(self._ckpt, self._events[:n], self._fold_sensors)
            del self._events[:n]

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        frames = self._store.frames(sensors)
        if not frames or self._ckpt is None:
            return None
        used = frozenset(f.sensor for f in frames)
        self._fold_sensors = used
        x, P = self._output(self._run(self._ckpt, self._events, used), t)
        return self._result(t, frames, x, P)
