"""Safety gating: which sensors may enter the fusion, and when the loop must hold.

Policy (pure: frames and the time are passed in):

- A sensor is **healthy** when its newest frame is younger than ``timeout_s`` (``now −
  t_capture``) and its state is ``tracking``, or ``searching`` while its last *measured* frame
  (one with a raw depth ``z``) is still younger than ``timeout_s``. A searching tracker only
  predicts, so its covariance grows and the fusion weighs it down by itself; past the timeout
  its track is a pure extrapolation and leaves. ``warming_up`` (start-up drift) and ``lost``
  never enter.
- No healthy sensor → mode ``hold``, ``beam_hold`` True, ``u = 0`` (the actuator closes both
  valves on hold), with the reason naming each sensor's problem.
- A disagreement between the two cameras (central's tests are the CUSUMs of
  :mod:`fusion_svc.central.disagreement`, or, for cameras with slow errors, the window test of
  :mod:`fusion_svc.central.disagreement_window`; :class:`DisagreementTest` here is the earlier
  per-tick χ² test on the tracks, kept for comparison in ``bench fusion``) keeps the loop in
  ``track`` but sets ``beam_hold`` with the reason: the head position is not trustworthy
  enough to irradiate, yet keeping the valves controlled is safer than freezing. A camera the
  test names as the shifted one leaves the fusion until the cameras agree again
  (:class:`ShiftedCamera`); if it is the only healthy one left, the loop holds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from ..config import SENSORS
from ..wire import TrackFrame

__all__ = ["HOLD_U_MA", "SensorHealth", "SafetyDecision", "SafetyMonitor", "ShiftedCamera",
           "CameraGate", "Disagreement", "DisagreementTest"]

#: the command sent with mode ``hold``: no current, both valves closed
HOLD_U_MA = 0.0


@dataclass(frozen=True, slots=True)
class SensorHealth:
    """One sensor's verdict.

    sensor : name;  healthy : bool;  reason : '' when healthy, else why not
    age_s : float or None, s since the newest frame's capture (None: never seen)
    state : the newest frame's tracker state, or None
    """

    sensor: str
    healthy: bool
    reason: str
    age_s: float | None
    state: str | None


@dataclass(frozen=True, slots=True)
class SafetyDecision:
    """What the loop does this tick.

    mode : ``track`` | ``hold``
    beam_hold : bool, True asks the linac to hold the beam
    healthy : tuple of the healthy sensors' names (fixed order)
    reason : '' when all is well, else why (for the status file and the log)
    sensors : per-sensor :class:`SensorHealth`
    """

    mode: str
    beam_hold: bool
    healthy: tuple[str, ...]
    reason: str
    sensors: tuple[SensorHealth, ...]


class SafetyMonitor:
    """Keeps each sensor's newest frame time, state and last measurement time.

    Parameters
    ----------
    sensors : the sensors expected (default both cameras)
    timeout_s : float, s, a sensor silent (or unmeasured) for longer is unhealthy
    """

    def __init__(self, sensors: Iterable[str] = SENSORS, *, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: expected > 0 s, found {timeout_s!r}")
        self.sensors = tuple(sensors)
        self.timeout_s = float(timeout_s)
        self._t_newest: dict[str, float] = {}
        self._state: dict[str, str] = {}
        self._t_measured: dict[str, float] = {}

    def add(self, frame: TrackFrame) -> None:
        """Note a track frame (older than the newest one held: ignored)."""
        s = frame.sensor
        if s not in self.sensors:
            return
        if frame.t_capture < self._t_newest.get(s, -np.inf):
            return
        self._t_newest[s] = frame.t_capture
        self._state[s] = frame.state
        if frame.z is not None:
            self._t_measured[s] = frame.t_capture

    def health(self, sensor: str, now: float) -> SensorHealth:
        """The verdict for one sensor at time ``now`` (s)."""
        t = self._t_newest.get(sensor)
        if t is None:
            return SensorHealth(sensor, False, "no frame yet", None, None)
        age = now - t
        state = self._state[sensor]
        if age > self.timeout_s:
            return SensorHealth(sensor, False, f"silent for {age:.2f} s "
                                f"(timeout {self.timeout_s:g} s)", age, state)
        if state == "tracking":
            return SensorHealth(sensor, True, "", age, state)
        if state == "searching":
            t_m = self._t_measured.get(sensor)
            if t_m is not None and now - t_m <= self.timeout_s:
                return SensorHealth(sensor, True, "", age, state)
            return SensorHealth(sensor, False, "searching with no face for longer than "
                                f"{self.timeout_s:g} s", age, state)
        return SensorHealth(sensor, False, f"state {state}", age, state)

    def assess(self, now: float, *, disagreement: str = "") -> SafetyDecision:
        """The decision at time ``now`` (s); ``disagreement``: a reason from the χ² test, or ''."""
        verdicts = tuple(self.health(s, now) for s in self.sensors)
        healthy = tuple(v.sensor for v in verdicts if v.healthy)
        if not healthy:
            reason = "no healthy sensor: " + "; ".join(f"{v.sensor} {v.reason}"
                                                       for v in verdicts)
            return SafetyDecision("hold", True, (), reason, verdicts)
        if disagreement:
            return SafetyDecision("track", True, healthy, disagreement, verdicts)
        return SafetyDecision("track", False, healthy, "", verdicts)


class ShiftedCamera:
    """The camera the disagreement test found shifted, remembered until the cameras agree.

    A camera the test names leaves the fusion (the other carries on) and the beam stays held.
    It stays out while the other camera is gone too — the test cannot run on one camera, so
    then no camera is trusted and the loop holds — and until both are healthy again and the
    test has been quiet for ``clear_s``: long enough for the difference test to find a bias
    that is still there (5 mm: p90 1.5 s). Pure: the test's results and the time come in.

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

    def update(self, t: float, result) -> None:
        """Take one tick's disagreement result (anything with ``flagged`` and ``suspect``;
        None when the test could not run: fewer than two healthy cameras)."""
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
    shifted one. Central's core and the fusion bench both run their ticks through this.

    Parameters
    ----------
    test : the disagreement test (anything with ``update(t)`` and ``reset()``), or None
    clear_s : float, s, see :class:`ShiftedCamera`
    """

    def __init__(self, test=None, *, clear_s: float = 5.0) -> None:
        self.test = test
        self.shifted = ShiftedCamera(clear_s=clear_s)

    def update(self, t: float, healthy: tuple[str, ...]) -> tuple[object, tuple[str, ...]]:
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

    def holds_beam(self, result) -> bool:
        """Whether the cameras hold the beam after the tick that gave ``result`` (as
        :meth:`update` returned it): the test's flag is up, or a camera it named is still out
        of the fusion."""
        return bool(result is not None and result.flagged) or self.shifted.name is not None


@dataclass(frozen=True, slots=True)
class Disagreement:
    """One χ² test of the track difference.

    statistic : float, the normalised squared difference (see the test)
    threshold : float, the χ² quantile it is compared with
    flagged : bool, the flag: raised when statistic > threshold, held by the hysteresis
    suspect : always None: the test cannot tell which camera is wrong (the field lets
        :class:`ShiftedCamera` take this result like the CUSUM tests')
    """

    statistic: float
    threshold: float
    flagged: bool
    suspect: None = None


class DisagreementTest:
    """χ² test on the difference of the two tracks, with a learnt covariance scale.

    With ``Δ = x₁ − x₂`` (depth mm, rate mm/s) and its covariance from the tracks' own,
    ``T = P₁ + P₂ − P₁₂ − P₁₂ᵀ`` (``P₁₂`` the carried cross-covariance), each tick (the
    track-to-track association test of Bar-Shalom, 2 dof)::

        s = Δ̄ᵀ (c·T)⁻¹ Δ̄  >  χ²₂(1 − α)   →  flag (beam hold)

    ``Δ̄`` is the mean of the last ``window`` ticks (1: the tick itself; the tracks are
    already smoothed, a longer window adds delay). The rate component matters: a camera that
    suddenly reads long makes its filter see a motion, so the rates disagree before the
    depths have. ``c`` is the covariance consistency scale: the trackers' declared ``R``
    (70/60 mm²) is 3–5× the cameras' real noise (22.7/11.5 mm²), so ``T`` alone is far too
    large to see a 5 mm bias. ``c`` is learnt as the mean of ``Δ̄ᵀ T⁻¹ Δ̄ / dof`` (1 when the
    covariances are right) over the last ``history`` unflagged ticks, clipped to
    ``[c_min, 1]`` (never less sensitive than the declared covariances); a tick enters the
    history only ``guard`` ticks later and only if no flag was raised meanwhile, so the onset
    of a bias is not learnt before it can raise the flag. The test is against 0, so a bias
    present from the start is flagged too (the flag stops learning). Until ``min_history``
    ticks are known, ``c = 1``. (The mean, not the median: ``Δ`` is strongly correlated in
    time, and the median of a correlated χ² series over a window is badly biased low.)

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

    def __init__(self, *, window: int = 1, alpha: float = 1e-4, history: int = 2000,
                 min_history: int = 100, guard: int = 40, c_min: float = 0.05,
                 release: int = 10, dof: int = 2) -> None:
        from scipy.stats import chi2
        if window < 1:
            raise ValueError(f"window: expected >= 1 tick, found {window!r}")
        if not 0 < alpha < 1:
            raise ValueError(f"alpha: expected 0 < alpha < 1, found {alpha!r}")
        if not 1 <= min_history <= history:
            raise ValueError(f"min_history: expected 1 <= min_history <= history, found "
                             f"{min_history!r} (history {history!r})")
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
            raise ValueError(f"x1 − x2, T: expected shapes ({self.dof},), ({self.dof}, "
                             f"{self.dof}), found {d.shape}, {T.shape}")
        self._d.append(d)
        del self._d[:-self.window]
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
                del self._q[:-self.history]
        return Disagreement(stat, self.threshold, self.flagged)
