"""What every fusion method shares: the :class:`Fuser` interface, the fused estimate, the
newest-frame store and the track-to-track bases.

A :class:`Fuser` is handed each new :class:`~fusion_svc.wire.TrackFrame` in arrival order
(:meth:`Fuser.add`) and, at each control tick, fuses the tracks of the sensors the gate
trusts, each predicted to the control instant with the constant-velocity model of
:mod:`fusion_svc.motion` (:meth:`Fuser.estimate`)::

    x_i = F(t − t_i) x_i(t_i),   P_i = F P_i(t_i) Fᵀ + Q(t − t_i)

Time: a frame whose ``t_capture`` is not newer than the one already held for its sensor is
late or out of order (a newer estimate of the same filter already contains everything it
carries). :class:`NewestFrames` is the one place that rule is written; every consumer of
track frames in central (the fusers, the sensor health, the disagreement tests) keeps its
frames through it. Frames of the two cameras may arrive out of capture order relative to each
other: the methods that need capture order (the cross-covariance recursion, the centralized
filters) insert them in capture order within a short replay window.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Collection, Mapping, Protocol

import numpy as np

from ... import motion
from ...wire import TrackFrame

__all__ = [
    "FusedEstimate",
    "Fuser",
    "NewestFrames",
    "TrackFuser",
    "TwoTrackFuser",
    "frame_state",
    "predict_frame",
]


@dataclass(frozen=True, slots=True)
class FusedEstimate:
    """Central's fused estimate at one control instant.

    Attributes
    ----------
    t : float, s, monotonic control instant the estimate refers to
    x : (2,) array, [d mm, ḋ mm/s], depth along the v2 optical axis and its rate
    P : (2, 2) array, covariance of ``x`` (mm², mm²/s, mm²/s²)
    sensors : the sensors whose tracks were fused, in a fixed order
    t_capture_oldest : float, s, capture time of the oldest camera frame behind the estimate
    """

    t: float
    x: np.ndarray
    P: np.ndarray
    sensors: tuple[str, ...]
    t_capture_oldest: float


class Fuser(Protocol):
    """One fusion method. Pure: no I/O, time is passed in.

    Attributes
    ----------
    late : mapping sensor → number of frames ignored as late or out of order
    """

    late: Mapping[str, int]

    def add(self, frame: TrackFrame) -> None:
        """Take one new track frame (every frame, in arrival order)."""

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        """Fuse the tracks of ``sensors`` predicted to ``t`` (s); None if none of them has one."""

    def diagnostics(self) -> dict[str, object]:
        """What the method estimates besides the state, as plain values for the status file:
        ``noise_R_mm2`` (each camera's estimated noise variance, or None when the method does
        not estimate it) and ``cross_cov`` (the cross-covariance recursion's counters, or
        None when the method does not carry it)."""


class NewestFrames:
    """The newest frame of each sensor; a frame not newer (by ``t_capture``) than the one held
    is late or out of order, ignored and counted.

    Attributes
    ----------
    newest : dict sensor → the newest :class:`TrackFrame`
    late : dict sensor → frames ignored because their ``t_capture`` was not newer
    """

    __slots__ = ("newest", "late")

    def __init__(self) -> None:
        self.newest: dict[str, TrackFrame] = {}
        self.late: dict[str, int] = {}

    def add(self, frame: TrackFrame) -> bool:
        """Keep ``frame`` if it is newer than the one held; returns whether it was kept."""
        held = self.newest.get(frame.sensor)
        if held is not None and frame.t_capture <= held.t_capture:
            self.late[frame.sensor] = self.late.get(frame.sensor, 0) + 1
            return False
        self.newest[frame.sensor] = frame
        return True

    def frames(self, sensors: Collection[str]) -> list[TrackFrame]:
        """The held frames of ``sensors`` (those that have one), sorted by sensor name."""
        return [self.newest[s] for s in sorted(set(sensors)) if s in self.newest]


def frame_state(frame: TrackFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(x, P)`` of a track frame as float arrays of shape (2,) and (2, 2)."""
    return np.array(frame.x, dtype=float), np.array(frame.P, dtype=float)


def predict_frame(frame: TrackFrame, t: float, sigma_a2: float) -> tuple[np.ndarray, np.ndarray]:
    """The frame's track predicted from its ``t_capture`` to ``t`` (s).

    A frame captured after ``t`` (a sub-millisecond race between clock reads) is used as is:
    the prediction step ``t − t_capture`` is clamped at 0.
    """
    x, P = frame_state(frame)
    return motion.predict(x, P, max(0.0, t - frame.t_capture), sigma_a2)


class TrackFuser(ABC):
    """Base of the methods that keep the newest track of each sensor (late frames ignored).
    Subclasses implement :meth:`estimate`; a subclass that needs more of each frame overrides
    :meth:`_accepted`, called for every frame the store kept.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    """

    def __init__(self, *, sigma_a2: float) -> None:
        self.sigma_a2 = float(sigma_a2)
        self._store = NewestFrames()

    @property
    def late(self) -> Mapping[str, int]:
        return self._store.late

    def add(self, frame: TrackFrame) -> None:
        if self._store.add(frame):
            self._accepted(frame)

    def _accepted(self, frame: TrackFrame) -> None:  # noqa: B027 (a hook: empty by default)
        """Hook: every frame the store kept."""

    def diagnostics(self) -> dict[str, object]:
        return {"noise_R_mm2": None, "cross_cov": None}

    def tracks(
        self, t: float, sensors: Collection[str]
    ) -> list[tuple[TrackFrame, np.ndarray, np.ndarray]]:
        """``(frame, x, P)`` of each of ``sensors`` that has a track, predicted to ``t``,
        sorted by sensor name."""
        return [(f, *predict_frame(f, t, self.sigma_a2)) for f in self._store.frames(sensors)]

    @abstractmethod
    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        """Fuse the tracks of ``sensors`` at time ``t`` (each method's rule)."""

    @staticmethod
    def _result(t: float, frames: list[TrackFrame], x: np.ndarray, P: np.ndarray) -> FusedEstimate:
        return FusedEstimate(
            t=t,
            x=np.asarray(x, dtype=float),
            P=0.5 * (P + P.T),
            sensors=tuple(f.sensor for f in frames),
            t_capture_oldest=min(f.t_capture for f in frames),
        )


class TwoTrackFuser(TrackFuser):
    """A track-to-track rule for two sensors: one track alone passes through as it is; two are
    combined by :meth:`_fuse_pair` (Bar-Shalom–Campo, covariance intersection)."""

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        tr = self.tracks(t, sensors)
        if not tr:
            return None
        if len(tr) == 1:
            f, x, P = tr[0]
            return self._result(t, [f], x, P)
        (f1, x1, P1), (f2, x2, P2) = tr
        x, P = self._fuse_pair(t, x1, P1, x2, P2)
        return self._result(t, [f1, f2], x, P)

    @abstractmethod
    def _fuse_pair(
        self, t: float, x1: np.ndarray, P1: np.ndarray, x2: np.ndarray, P2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The fused ``(x, P)`` of two tracks predicted to ``t``."""
