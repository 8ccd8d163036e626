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

``bar-shalom-campo``, ``ci``, ``centralized``, ``adaptive``
    See :mod:`fusion_svc.central.fusion_bsc`, :mod:`fusion_svc.central.fusion_ci`,
    :mod:`fusion_svc.central.fusion_kf` and :mod:`fusion_svc.central.fusion_imm`.

Time: a frame whose ``t_capture`` is not newer than the one already held for its sensor is
late or out of order; it is ignored and counted in :attr:`Fuser.late` (a newer estimate of the
same filter already contains everything it carries). Frames of the two cameras may arrive out
of capture order relative to each other: the cross-covariance recursion and the centralized
filters insert them in capture order (a short replay window). A tracker restart (``seq`` going
back, or a new ``src``) restarts the cross-covariance at 0.

Default method: ``adaptive``
----------------------------
Chosen from ``fusion-svc bench fusion`` (seed 2015, 24 Monte-Carlo runs of 30 s per scenario,
the real cameras' noise 22.7 / 11.5 mm² under the trackers' declared 70 / 60 mm²; RMSE ratio to
``centralized`` / mean NEES / fraction of ticks with the 2-dof NEES inside the 95 % bounds /
std of the fused depth error, mm)::

              static          raise           step
    naive     .96/.24/.75/.83 .97/.24/.77/.84 .98/.36/.78/.92
    bsc       .96/.21/.70/.83 .97/.21/.72/.84 .98/.29/.74/.92
    ci        1.2/.21/.72/1.1 1.2/.21/.72/1.1 1.2/.27/.77/1.1
    central.  1.0/.24/.75/.86 1.0/.24/.76/.87 1.0/.33/.78/.94
    adaptive  .54/.88/.912/.46 .76/2.2/.902/.65 .79/6.0/.897/.74

              drift           dropout         bias
    naive     .97/.24/.76/.83 .98/.27/.76/.97 .99/.33/.74/1.0
    bsc       .96/.21/.71/.83 .98/.24/.72/.97 .99/.30/.72/1.0
    ci        1.2/.20/.71/1.0 1.2/.23/.72/1.1 .98/.22/.71/1.1
    central.  1.0/.24/.76/.86 1.0/.26/.76/.99 1.0/.32/.74/1.0
    adaptive  .56/.94/.910/.48 .53/.90/.910/.51 .57/.97/.920/.56

``raise`` is the demo's commanded 10 mm raise as the closed loop makes it (the published LQG on
the simulated bladder: up to 2.3 mm/s, 3 mm overshoot); ``step`` a 10 mm move in 2 s, faster
than the bladder moves the head (a patient's own move). In ``bias``, central's disagreement
test names the biased camera after ~0.5–0.7 s in most runs and it leaves the fusion, for
every method alike; see :mod:`.disagreement` (and ``disagreement.bias_outcome`` in the
bench JSON for the runs where it is not, or where another camera is named).

- Honesty: every track method and ``centralized`` inherit the declared ``R`` (3–5× the real
  noise): NEES ≈ 0.2–0.4, only 70–78 % of ticks inside the bounds. ``adaptive`` estimates each
  camera's real noise from the tracker innovations the frames carry
  (:mod:`~fusion_svc.central.noise`) and is close to consistent: 90–92 % inside the bounds in
  every scenario; the 2 s ``step`` is at the edge (0.897, 6.2 % too cautious, 4.1 % too sure;
  batches of 8 runs give 0.86–0.91). What limits it:

  * Too cautious at rest: against a head that does not move at all, *every* steady-state
    constant-velocity filter reports ~1.3× its real depth variance and 4× its real rate
    variance, NEES mean 1.0 instead of 2 and only 93 % inside the bounds, whatever its process
    noise (``static_truth_nees`` in the bench JSON: q = 0.02 … 30 give the same). Every
    scenario is mostly rest, so ~92 % is the most such a filter can reach.
  * Too sure at the onset of a move: in the first 0.5 s of the 2 s step the head moves 1 mm,
    under the noise of the cameras' samples, so a filter sure that the head rests cannot see
    it sooner; the IMM moves to its moving model ~0.5–1 s in.
  * The sojourn times set the balance. The former default (τ_quiet 1000 s, τ_move 0.5 s),
    tuned on the 2 s step alone, claimed the head at rest through much of the commanded raise:
    0.715 inside the bounds, 26 % of ticks too sure (24 runs of other seeds; 12 more: 0.713),
    for a static std of 0.39 mm. τ_quiet 100 s / τ_move 1 s (the same 24 runs: static 0.917,
    raise 0.908, step 0.889) costs 0.07 mm of static std. τ_quiet 200 / 300 s: raise 0.86 / 0.83;
    q_quiet 0.01–0.05, τ_move 2 s, q_move 60: within ±0.02 of the default everywhere, the
    step at 0.885–0.89 in all of them. A third, slow mode (q 0.3–3, τ 5–30 s) did no better.
  * A plain Kalman filter with q = 30 and the estimated R reaches ≥ 0.90 everywhere but at
    0.90 mm static std.
- Accuracy: ``adaptive`` has about half the RMSE of ``centralized`` at rest (static fused std
  0.46 mm, target ≤ 0.5; every other method 0.83–1.06 mm, limited by the trackers' fast
  σ_a² = 2000), 0.76× during the commanded raise, 0.79× during the 2 s step (its largest
  tick-to-tick step of the error there is 2.9 mm at the onset) and 0.57× with a biased camera
  (weights from the real noise until the biased camera is named and left out).
- The controller's command is not used. The published model's response to the command does
  not describe the real head well enough to predict its motion: on the real identification
  runs (``../shared/data/srs2015/ident``; ``command_model`` in the bench JSON) the depth
  changes it predicts over 0.24–2 s correlate −0.15…−0.17 (``fgwn``, last 40 %),
  +0.22…+0.42 (``sawtooth``, its period assumed 0.048 s) and ~0 (``sawtooth_val``) with the
  measured ones, at 3.3–3.8×, 0.4–0.5× and 0.6–0.7× their size. A fusion that predicted motion
  from ``u`` with that model would look perfect in the simulator, whose plant *is* that
  model, and be wrong on the testbed.
- Where it is worse: in the bench's ``matched`` run (truth drawn from the trackers' own
  model: a head accelerating all the time at σ_a ≈ 45 mm/s², noise at the declared R) the
  quiet prior is wrong: RMSE 1.21× ``centralized``, NEES inside the bounds 55 %. A head on
  the bladder (identified time constant ~8 s) does not move like that; if it did, use
  ``central.fusion = "centralized"`` or raise ``central.fusion_q_move`` /
  ``fusion_tau_move_s``.
- ``ci`` is 15–24 % worse and jumps when ω flips; ``bar-shalom-campo`` is the best of the
  track-only methods (no raw measurements needed: the method to use when ``z`` is not sent).
- **The real cameras' noise is not white, and every figure above assumes it is.** The
  simulator's noise is white at the real cameras' static-target variance; the real
  static-target logs (``../shared/data/srs2015/sensor_logs/static``) have that variance but
  stay off for seconds: means of 1 s vary 6.3× (Xbox) and 2.3× (v2) what white noise would
  give (:mod:`fusion_svc.sysid.camera_noise`, fitted on what the trackers' 5σ gate passes:
  Xbox at 700 mm white 17.2 + slow 6.09 mm², τ 1.0 s; v2 white 8.2 + slow 0.77 mm², τ 2.3 s,
  from a log of only 35 s). The Xbox's errors are also heavy-tailed: 5.6 % of its samples read
  ≥ 11 mm long, in bursts of up to 12, and carry two thirds of its variance. Played through
  the bench's trackers and central tick (``recorded_noise`` in the bench JSON, 4 runs of 30 s
  per pairing; the v2 figures rest on its one log), ``adaptive`` at rest, and beside it with
  the slow errors as states (:mod:`.fusion_slow`; ``central.fusion_slow_var_mm2`` /
  ``fusion_slow_tau_s``, set in ``config/testbed.toml``)::

                            adaptive                   with the slow errors as states
                            in bounds too sure  std    in bounds too sure  std
      simulator (white)       .912     .001  0.46 mm     .789     .000  0.48 mm
      Xbox log, v2 white      .925     .018  0.56        .819     .000  0.51
      v2 log, Xbox white      .804     .130  0.66        .852     .000  0.71
      both logs               .755     .220  0.82        .903     .000  0.80

  ``adaptive`` averages the slow errors down as if they were white and claims a precision
  they do not allow. With them as states it is never too sure, at about the same std;
  no method meets the static std target (≤ 0.5 mm) on both logs (the others: 1.06–1.17 mm).
  On the simulator's white noise the states only cost caution, so they are the testbed's
  setting, not the default. On errors drawn from the fitted models (``fusion_fitted``, 8 runs
  per scenario), ``config/testbed.toml``'s fusion (slow states, window test) against the
  default: inside the bounds .933 / .860 / .884 / .954 / .925 (static, raise, step, dropout,
  bias) against .792 / .729 / .788 / .793 / .824, at 0.84–1.2 mm RMSE against 1.0–1.4 mm.
  The simulated cameras can make the slow errors
  (``config/sim-recorded-noise.toml``); see README for a demo so configured.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Collection, Mapping, Protocol

import numpy as np

from .. import motion
from ..config import SENSORS
from ..errors import ConfigError
from ..wire import TrackFrame
from .crosscov import CrossCovariance

__all__ = ["FusedEstimate", "Fuser", "TrackPair", "TrackStore", "TrackFuser", "TwoTrackFuser",
           "NaiveFuser", "METHODS", "DEFAULT_METHOD", "make_fuser", "frame_state",
           "predict_frame"]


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


class TrackFuser(ABC):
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

    @abstractmethod
    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        """Fuse the tracks of ``sensors`` at time ``t`` (each method's rule)."""

    @staticmethod
    def _result(t: float, frames: list[TrackFrame], x: np.ndarray,
                P: np.ndarray) -> FusedEstimate:
        return FusedEstimate(t=t, x=np.asarray(x, dtype=float), P=0.5 * (P + P.T),
                             sensors=tuple(f.sensor for f in frames),
                             t_capture_oldest=min(f.t_capture for f in frames))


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
    def _fuse_pair(self, t: float, x1: np.ndarray, P1: np.ndarray, x2: np.ndarray,
                   P2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fused ``(x, P)`` of two tracks predicted to ``t``."""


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


def _bsc(sigma_a2: float, params: Any) -> Fuser:
    from .fusion_bsc import BarShalomCampoFuser
    return BarShalomCampoFuser(sigma_a2=sigma_a2)


def _ci(sigma_a2: float, params: Any) -> Fuser:
    from .fusion_ci import CovarianceIntersectionFuser
    return CovarianceIntersectionFuser(sigma_a2=sigma_a2)


def _kf(sigma_a2: float, params: Any) -> Fuser:
    from .fusion_kf import CentralizedFuser
    return CentralizedFuser(sigma_a2=sigma_a2)


def _adaptive(sigma_a2: float, params: Any) -> Fuser:
    from .fusion_imm import AdaptiveFuser
    if params is not None and params.slow:      # the cameras' slow errors as states
        from .fusion_slow import SlowErrorFuser
        return SlowErrorFuser(sigma_a2=sigma_a2, params=params)
    return AdaptiveFuser(sigma_a2=sigma_a2, params=params)


#: method name → factory(sigma_a2, params); ``params``: the
#: :class:`~fusion_svc.central.fusion_imm.ImmParams` of ``adaptive`` (None: defaults)
METHODS: dict[str, Callable[[float, Any], Fuser]] = {
    "naive": lambda q, _: NaiveFuser(sigma_a2=q),
    "bar-shalom-campo": _bsc,
    "ci": _ci,
    "centralized": _kf,
    "adaptive": _adaptive,
}

#: the method central uses unless told otherwise (why: see the module docstring)
DEFAULT_METHOD = "adaptive"


def make_fuser(method: str, *, sigma_a2: float, params: Any = None) -> Fuser:
    """Build the fuser named ``method`` (one of :data:`METHODS`).

    Parameters
    ----------
    method : str, fusion method name
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model (> 0)
    params : :class:`~fusion_svc.central.fusion_imm.ImmParams` of ``adaptive``, or None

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
    return METHODS[method](float(sigma_a2), params)
