"""Track-to-track fusion of the local camera tracks, at the control instant.

Every fusion method is a :class:`Fuser`: it is handed each new
:class:`~fusion_svc.wire.TrackFrame` in arrival order (:meth:`Fuser.add`) and, at each control
tick, fuses the tracks of the sensors the safety gate calls healthy, each predicted to the
control instant with the constant-velocity model of :mod:`fusion_svc.motion`
(:meth:`Fuser.estimate`). Methods (``fusion-svc central --fusion METHOD``):

``naive``
    The published variance-weighted rule, which treats the local tracks as independent:

    .. math::

        P_F = \\Big(\\sum_i P_i^{-1}\\Big)^{-1},\\qquad
        x_F = P_F \\sum_i P_i^{-1} x_i

    where ``(x_i, P_i)`` is track ``i`` predicted to the control instant ``t``:
    ``x_i = F(t − t_i) x_i(t_i)``, ``P_i = F P_i(t_i) Fᵀ + Q(t − t_i)``. Both local filters
    share the motion model and its process noise, so their errors are correlated and this
    ``P_F`` is over-confident (see issue #4 for the methods that fix it).

``bar-shalom-campo``, ``ci``, ``centralized``
    See :mod:`fusion_svc.central.fusion_bsc`, :mod:`fusion_svc.central.fusion_ci` and
    :mod:`fusion_svc.central.fusion_kf`.

Time: a frame whose ``t_capture`` is not newer than the one already held for its sensor is
late or out of order; it is ignored and counted in :attr:`Fuser.late` (a newer estimate of the
same filter already contains everything it carries). Frames of the two cameras may arrive out
of capture order relative to each other: the cross-covariance recursion and the centralized
filter insert them in capture order (a short replay window). A tracker restart (``seq`` going
back, or a new ``src``) restarts the cross-covariance at 0.

Default method: ``bar-shalom-campo``
------------------------------------
Chosen from ``fusion-svc bench fusion`` (seed 2015; RMSE ratio to ``centralized`` / mean NEES /
fraction of ticks with NEES inside the 95 % bounds)::

                 static        step          drift         dropout       bias          matched
    naive        0.965/.21/.71 0.989/.37/.80 0.962/.21/.73 0.980/.22/.77 0.996/2.1/.93 0.991/2.36/.92
    bsc          0.962/.18/.65 0.988/.30/.76 0.960/.18/.67 0.976/.19/.73 0.990/1.8/.91 0.991/1.78/.95
    ci           1.182/.18/.65 1.271/.29/.78 1.236/.19/.70 1.160/.18/.71 0.899/.83/.67 1.402/1.97/.97
    centralized  1.000/.21/.71 1.000/.33/.77 1.000/.21/.73 1.000/.22/.77 1.000/1.9/.92 1.000/2.06/.92

- Accuracy: ``bar-shalom-campo`` is within 1 % of ``centralized`` or better everywhere (it
  beats it with the real cameras' noise, where the filters' R = 70/60 mm² overstates the
  noise and the ``centralized`` filter is no longer the optimum); ``ci`` is 16–40 % worse
  (better only under the bias, by leaning on one camera) and jumps by up to 10 mm when ω
  flips between the tracks.
- Honesty: in ``matched`` (truth and noise drawn from the filters' own model, the only case
  where NEES can be judged) ``naive`` is over-confident (mean NEES 2.36 > 2: it ignores
  the common process noise), ``bar-shalom-campo`` is consistent (1.78, 95 % in bounds).
  With the real cameras' noise every method has NEES ≈ 0.2 (below the bounds 30 % of the
  time): the trackers' R is 3–5× the real noise, which no fusion rule can undo.
- ``centralized`` needs every raw measurement in time order and replays a window each tick;
  the track methods only need the newest frame of each sensor (and the gains for P₁₂).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Collection, Mapping, Protocol

import numpy as np

from .. import motion
from ..config import SENSORS
from ..errors import ConfigError
from ..wire import TrackFrame
from .crosscov import CrossCovariance

__all__ = ["FusedEstimate", "Fuser", "TrackPair", "TrackStore", "TrackFuser", "NaiveFuser", "METHODS", "DEFAULT_METHOD",
           "make_fuser", "frame_state", "predict_frame"]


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


#: two tracks at a common time and their cross-covariance: ((x₁, P₁), (x₂, P₂), P₁₂)
TrackPair = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], np.ndarray]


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

    def pair(self, t: float, sensors: Collection[str]) -> TrackPair | None:
        """The two local tracks of ``sensors`` at ``t`` with their cross-covariance (for the
        disagreement test); None unless exactly two sensors have a track."""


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


class TrackStore:
    """The newest frame of each sensor, with late and out-of-order frames ignored and counted.

    Attributes
    ----------
    newest : dict sensor → the newest :class:`TrackFrame` (by ``t_capture``)
    late : dict sensor → frames ignored because their ``t_capture`` was not newer
    """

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


class TrackFuser:
    """Base of the track-to-track methods: the newest track of each sensor, late frames
    ignored, and the two tracks' cross-covariance carried along
    (:class:`~fusion_svc.central.crosscov.CrossCovariance`) for :meth:`pair` and the methods
    that need it. Subclasses implement :meth:`estimate`.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    sensors : the two sensors whose cross-covariance is carried (default both cameras)
    """

    def __init__(self, *, sigma_a2: float, sensors: tuple[str, str] = SENSORS) -> None:
        self.sigma_a2 = float(sigma_a2)
        self._store = TrackStore()
        a, b = sorted(sensors)
        self.cross = CrossCovariance(a, b, sigma_a2=self.sigma_a2)

    @property
    def late(self) -> Mapping[str, int]:
        return self._store.late

    def add(self, frame: TrackFrame) -> None:
        if self._store.add(frame):
            self.cross.add(frame)

    def tracks(self, t: float, sensors: Collection[str]) -> list[tuple[TrackFrame, np.ndarray,
                                                                       np.ndarray]]:
        """``(frame, x, P)`` of each of ``sensors`` that has a track, predicted to ``t``,
        sorted by sensor name."""
        return [(f, *predict_frame(f, t, self.sigma_a2)) for f in self._store.frames(sensors)]

    def pair(self, t: float, sensors: Collection[str]) -> TrackPair | None:
        """The two tracks of ``sensors`` predicted to ``t`` with their carried
        cross-covariance; None unless exactly two sensors have a track."""
        tr = self.tracks(t, sensors)
        if len(tr) != 2:
            return None
        (_, x1, P1), (_, x2, P2) = tr
        return (x1, P1), (x2, P2), self.cross.at(t)

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        raise NotImplementedError

    @staticmethod
    def _result(t: float, frames: list[TrackFrame], x: np.ndarray,
                P: np.ndarray) -> FusedEstimate:
        return FusedEstimate(t=t, x=np.asarray(x, dtype=float), P=0.5 * (P + P.T),
                             sensors=tuple(f.sensor for f in frames),
                             t_capture_oldest=min(f.t_capture for f in frames))


class NaiveFuser(TrackFuser):
    """The published variance-weighted (information-sum) fusion; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    """

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        tr = self.tracks(t, sensors)
        if not tr:
            return None
        info = np.zeros((2, 2))
        info_x = np.zeros(2)
        for _, x, P in tr:
            Pinv = np.linalg.inv(P)
            info += Pinv
            info_x += Pinv @ x
        P_F = np.linalg.inv(info)
        return self._result(t, [f for f, _, _ in tr], P_F @ info_x, P_F)


def _bsc(sigma_a2: float) -> Fuser:
    from .fusion_bsc import BarShalomCampoFuser
    return BarShalomCampoFuser(sigma_a2=sigma_a2)


def _ci(sigma_a2: float) -> Fuser:
    from .fusion_ci import CovarianceIntersectionFuser
    return CovarianceIntersectionFuser(sigma_a2=sigma_a2)


def _kf(sigma_a2: float) -> Fuser:
    from .fusion_kf import CentralizedFuser
    return CentralizedFuser(sigma_a2=sigma_a2)


#: method name → factory(sigma_a2)
METHODS: dict[str, Callable[[float], Fuser]] = {
    "naive": lambda q: NaiveFuser(sigma_a2=q),
    "bar-shalom-campo": _bsc,
    "ci": _ci,
    "centralized": _kf,
}

#: the method central uses unless told otherwise (why: see the module docstring)
DEFAULT_METHOD = "bar-shalom-campo"


def make_fuser(method: str, *, sigma_a2: float) -> Fuser:
    """Build the fuser named ``method`` (one of :data:`METHODS`).

    Parameters
    ----------
    method : str, fusion method name
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model (> 0)

    Raises
    ------
    ConfigError
        If ``method`` is unknown or ``sigma_a2`` is not positive.
    """
    if method not in METHODS:
        raise ConfigError(f"fusion method: expected one of {', '.join(METHODS)}, "
                          f"found {method!r}")
    if not (isinstance(sigma_a2, (int, float)) and np.isfinite(sigma_a2) and sigma_a2 > 0):
        raise ConfigError(f"fusion sigma_a2: expected a finite number > 0 mm²/s⁴, "
                          f"found {sigma_a2!r}")
    return METHODS[method](float(sigma_a2))
