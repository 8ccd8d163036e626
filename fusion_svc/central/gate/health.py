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

The actuator's health (:class:`ActuatorHealth`) and the beam permit (:func:`beam_permit`):

- The actuator is **healthy** when its newest frame on the ``actuator`` pipe is younger than
  ``max_age_s`` (``now − t_send``), says ``track`` with the applied currents known
  (:attr:`~fusion_svc.wire.ActuatorFrame.applying`), and central's latest command reached the
  ``command`` pipe (a dead actuator leaves that pipe with no reader: the next write fails, so
  a killed actuator is found within one control period, before its frames grow old). Frames
  stamped ahead of central's clock by more than the skew are refused (never "newest").
- The permit: an e-stop (reason ``estop``) first, then the actuator (``actuator``), then the
  tick's own hold (its code); with none, the permit is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from ...config import SENSORS
from ...wire import ActuatorFrame, TrackFrame
from ..fusion.base import NewestFrames

__all__ = [
    "HOLD_U_MA",
    "SensorHealth",
    "SafetyDecision",
    "SafetyMonitor",
    "frame_time_problem",
    "ActuatorHealth",
    "Permit",
    "beam_permit",
]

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


class ActuatorHealth:
    """Whether the actuator applies central's commands, from its frames (pure: time passed in).

    Parameters
    ----------
    max_age_s : float, s, the newest frame must be younger (``central.actuator_max_age_s``)
    skew_s : float, s, how far ahead of central's clock a frame may be stamped
    """

    def __init__(self, *, max_age_s: float, skew_s: float = 0.05) -> None:
        if not max_age_s > 0:
            raise ValueError(f"max_age_s: expected > 0 s, found {max_age_s!r}")
        self.max_age_s = float(max_age_s)
        self.skew_s = float(skew_s)
        self.newest: ActuatorFrame | None = None
        self.refused = 0  # frames stamped ahead of the clock

    def add(self, frame: ActuatorFrame, now: float) -> bool:
        """Note a frame received at ``now`` (s); False when refused (stamped ahead of the
        clock by more than the skew) or older than the newest held."""
        if frame.t_send - now > self.skew_s:
            self.refused += 1
            return False
        if self.newest is not None and frame.t_send < self.newest.t_send:
            return False
        self.newest = frame
        return True

    def forced(self, now: float) -> str:
        """Why the actuator's valves are not central's to move at ``now`` (s), or '': its
        newest fresh frame says ``fault`` or ``estop``. Central then holds its controller
        too (no integration against valves that do not move); a merely silent or waiting
        actuator is not forced (central's commands are what starts it)."""
        f = self.newest
        if f is None or not now - f.t_send <= self.max_age_s or f.state not in ("fault", "estop"):
            return ""
        return f"actuator in state {f.state}" + (f": {f.reason}" if f.reason else "")

    def problem(self, now: float, *, delivered: bool) -> str:
        """Why the actuator is not known to apply the commands at ``now`` (s), or ''.

        ``delivered``: whether central's latest command reached the ``command`` pipe.
        """
        if not delivered:
            return "the command pipe has no reader or is full: the actuator is not reading"
        f = self.newest
        if f is None:
            return "no frame from the actuator yet"
        age = now - f.t_send
        if not age <= self.max_age_s:
            return f"actuator silent for {age * 1000:.0f} ms (limit {self.max_age_s * 1000:.0f} ms)"
        if not f.applying:
            why = f": {f.reason}" if f.reason else ""
            if f.state == "track":
                return "actuator cannot say what it applies (applied currents unknown)"
            return f"actuator in state {f.state}{why}"
        return ""


@dataclass(frozen=True, slots=True)
class Permit:
    """The beam permit of one tick.

    permit : bool;  reason : '' or the hold reason code;  detail : the reason in words
    """

    permit: bool
    reason: str
    detail: str


def beam_permit(
    *, tick_hold: bool, tick_code: str, tick_reason: str, actuator: str, estop: str
) -> Permit:
    """The permit (pure). ``estop``: '' or the e-stop in words; ``actuator``: '' or the
    actuator's problem (:meth:`ActuatorHealth.problem`); ``tick_hold``, ``tick_code``,
    ``tick_reason``: whether the tick holds the beam, its code and its words (a hold without a
    code is still a hold: code ``held``)."""
    if estop:
        return Permit(False, "estop", estop)
    if actuator:
        return Permit(False, "actuator", actuator)
    if tick_hold or tick_code:
        return Permit(False, tick_code or "held", (tick_reason or tick_code or "held")[:240])
    return Permit(True, "", "")
