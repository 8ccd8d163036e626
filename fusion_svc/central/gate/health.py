"""Sensor health: which cameras may enter the fusion, and when the loop must hold.

Policy (pure: frames and the time are passed in):

- A sensor is **healthy** when its newest frame is younger than ``timeout_s`` (``now −
  t_capture``) and its state is ``tracking``, or ``searching`` while its last *measured* frame
  (one with a raw depth ``z``) is still younger than ``timeout_s``. A searching tracker only
  predicts, so its covariance grows and the fusion weighs it down by itself; past the timeout
  its track is a pure extrapolation and leaves. ``warming_up`` (start-up drift) and ``lost``
  never enter.
- No healthy sensor → mode ``hold``, ``beam_hold`` True, ``u = 0`` (the actuator closes both
  valves on hold), with the reason naming each sensor's problem.
- A disagreement between the two cameras (a reason from :mod:`.camera_gate`'s test) keeps the
  loop in ``track`` but sets ``beam_hold`` with the reason: the head position is not
  trustworthy enough to irradiate, yet keeping the valves controlled is safer than freezing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from ...config import SENSORS
from ...wire import TrackFrame
from ..fusion.base import NewestFrames

__all__ = ["HOLD_U_MA", "SensorHealth", "SafetyDecision", "SafetyMonitor", "frame_time_problem"]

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


def frame_time_problem(frame: TrackFrame, now: float, *, skew_s: float, max_age_s: float) -> str:
    """Why a track frame must not be used at the receiver's time ``now`` (s), or ''.

    A frame stamped ahead of the receiver's clock by more than ``skew_s`` (its ``t_capture``
    or ``t_send``; one clock on one host) would become the "newest" of its sensor and make
    every genuine frame after it look late, and keep a silent camera healthy; a frame captured
    more than ``max_age_s`` ago (the sensor timeout) is too old to say anything about now.
    """
    ahead = max(frame.t_capture, frame.t_send) - now
    if ahead > skew_s:
        return f"stamped {ahead:.3f} s ahead of the receiver's clock (more than {skew_s:g} s)"
    age = now - frame.t_capture
    if age > max_age_s:
        return f"captured {age:.2f} s ago (older than the {max_age_s:g} s sensor timeout)"
    return ""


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
        self._frames = NewestFrames()
        self._t_measured: dict[str, float] = {}

    def add(self, frame: TrackFrame) -> None:
        """Note a track frame (not newer than the newest one held: ignored)."""
        if frame.sensor not in self.sensors or not self._frames.add(frame):
            return
        if frame.z is not None:
            self._t_measured[frame.sensor] = frame.t_capture

    def newest(self, sensor: str) -> TrackFrame | None:
        """The newest frame held for ``sensor`` (None: none yet)."""
        return self._frames.newest.get(sensor)

    def health(self, sensor: str, now: float) -> SensorHealth:
        """The verdict for one sensor at time ``now`` (s)."""
        f = self._frames.newest.get(sensor)
        if f is None:
            return SensorHealth(sensor, False, "no frame yet", None, None)
        age = now - f.t_capture
        state = f.state
        if age > self.timeout_s:
            return SensorHealth(
                sensor, False, f"silent for {age:.2f} s (timeout {self.timeout_s:g} s)", age, state
            )
        if state == "tracking":
            return SensorHealth(sensor, True, "", age, state)
        if state == "searching":
            t_m = self._t_measured.get(sensor)
            if t_m is not None and now - t_m <= self.timeout_s:
                return SensorHealth(sensor, True, "", age, state)
            return SensorHealth(
                sensor,
                False,
                f"searching with no face for longer than {self.timeout_s:g} s",
                age,
                state,
            )
        return SensorHealth(sensor, False, f"state {state}", age, state)

    def assess(self, now: float, *, disagreement: str = "") -> SafetyDecision:
        """The decision at time ``now`` (s); ``disagreement``: the cameras' disagreement reason,
        or ''."""
        verdicts = tuple(self.health(s, now) for s in self.sensors)
        healthy = tuple(v.sensor for v in verdicts if v.healthy)
        if not healthy:
            reason = "no healthy sensor: " + "; ".join(f"{v.sensor} {v.reason}" for v in verdicts)
            return SafetyDecision("hold", True, (), reason, verdicts)
        if disagreement:
            return SafetyDecision("track", True, healthy, disagreement, verdicts)
        return SafetyDecision("track", False, healthy, "", verdicts)
