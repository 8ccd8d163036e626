"""The frames of DESIGN.md as typed values: ``track``, ``command``, ``setpoint``, ``beam`` and
``actuator``, and the plain map each one is on the wire (:func:`to_json_dict`).

One of the parts of :mod:`fusion_svc.wire`, which re-exports everything here; import from
there. This part is what a frame *is*: the schema constants (version, frame size, the allowed
states, detectors and modes), the frozen dataclasses with the invariants a frame carries in
itself (a set-point gives exactly one of its two forms, a beam frame's permit and reason
agree), and the frame → map direction. It does no I/O and touches no bytes; checking an
untrusted decoded map, packing and the streaming decoder build on it (the module list is in
:mod:`fusion_svc.wire`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from .errors import FrameError

__all__ = [
    "SCHEMA_VERSION",
    "MAX_FRAME",
    "TRACK_STATES",
    "DETECTORS",
    "MODES",
    "ACTUATOR_STATES",
    "TrackFrame",
    "CommandFrame",
    "SetpointFrame",
    "BeamFrame",
    "ActuatorFrame",
    "Frame",
    "to_json_dict",
]

SCHEMA_VERSION = 1
#: one frame is one write of at most PIPE_BUF bytes
MAX_FRAME = 4096
TRACK_STATES = ("warming_up", "tracking", "searching", "lost")
DETECTORS = ("cpu", "opencl", "cuda")
MODES = ("track", "hold", "vent")
#: the actuator's states on the ``actuator`` pipe (DESIGN.md)
ACTUATOR_STATES = ("track", "hold", "vent", "estop", "fault")
#: a hold reason code on the beam pipe: a short identifier (``no_camera``, ``actuator``, …)
_CODE = re.compile(r"[a-z][a-z0-9_]{0,31}")


@dataclass(frozen=True, slots=True)
class TrackFrame:
    """A local track, tracker → central.

    Attributes
    ----------
    sensor : str, ``xbox360`` | ``kinect_v2``
    t_capture : float, s, monotonic time the camera frame behind this estimate was captured
    x : (d, ḋ), mm and mm/s, depth along the v2 optical axis and its rate
    P : 2×2 covariance of ``x`` (mm², mm²/s, mm²/s²), as nested tuples
    z : float or None, mm, the raw depth measured in this frame (None: no measurement)
    R : float, mm², measurement variance used by the local filter
    K : (k_d, k_ḋ) or None, the last Kalman gain (None: no update this frame)
    state : one of :data:`TRACK_STATES`
    face : (x, y, w, h) px in the colour image, or None
    fps : float, Hz, the tracker's recent frame rate
    detector : one of :data:`DETECTORS`
    """

    src: str
    seq: int
    t_send: float
    sensor: str
    t_capture: float
    x: tuple[float, float]
    P: tuple[tuple[float, float], tuple[float, float]]
    z: float | None
    R: float
    K: tuple[float, float] | None
    state: str
    face: tuple[int, int, int, int] | None
    fps: float
    detector: str
    type: str = field(default="track", init=False)


@dataclass(frozen=True, slots=True)
class CommandFrame:
    """A valve command, central → actuator.

    Attributes
    ----------
    t_capture : float, s, monotonic capture time of the oldest camera frame behind it
    u_mA : float, mA, signed: > 0 inflates through the inlet, < 0 deflates through the outlet
    mode : one of :data:`MODES`
    beam_hold : bool, True asks the linac to hold the beam
    ref_mm : float, mm, reference depth
    est_mm : float, mm, central's estimate of the depth
    """

    src: str
    seq: int
    t_send: float
    t_capture: float
    u_mA: float
    mode: str
    beam_hold: bool
    ref_mm: float
    est_mm: float
    type: str = field(default="command", init=False)


@dataclass(frozen=True, slots=True)
class SetpointFrame:
    """A set-point request, an operator tool (``fusion-svc setpoint``) → central.

    Exactly one of the two is given (the other is None; on the wire, absent). These bounds are
    only plausibility; whether the set-point is allowed (the bladder's travel, the largest
    step) is central's decision (:mod:`fusion_svc.central.control.reference`).

    Attributes
    ----------
    ref_mm : float or None, mm, the absolute set-point: depth along the v2 optical axis
    by_mm : float or None, mm, a move relative to central's current set-point (negative =
        closer to the camera = the head raised)
    """

    src: str
    seq: int
    t_send: float
    ref_mm: float | None = None
    by_mm: float | None = None
    type: str = field(default="setpoint", init=False)

    def __post_init__(self) -> None:
        if (self.ref_mm is None) == (self.by_mm is None):
            raise FrameError(
                "setpoint frame: expected exactly one of ref_mm (absolute) or by_mm "
                f"(relative), found ref_mm={self.ref_mm!r}, by_mm={self.by_mm!r}"
            )


@dataclass(frozen=True, slots=True)
class BeamFrame:
    """The beam permit, central → the interlock (pipe ``beam``), one per control tick.

    Fail-safe contract (DESIGN.md): a consumer that has no ``permit = True`` frame younger
    than 100 ms (``now − t_send``) holds the beam.

    Attributes
    ----------
    permit : bool, True: the beam may be on
    reason : '' with a permit; else the hold reason code, a short identifier (``no_camera``,
        ``disagree``, ``position``, ``settling``, ``startup``, ``actuator``, ``estop``,
        ``fusion``, ``command``, ``stopping``)
    detail : str, the reason in words for people ('' with a permit), at most 240 characters
    """

    src: str
    seq: int
    t_send: float
    permit: bool
    reason: str
    detail: str = ""
    type: str = field(default="beam", init=False)

    def __post_init__(self) -> None:
        if self.permit and self.reason:
            raise FrameError(f"beam frame: reason expected '' with a permit, found {self.reason!r}")
        if not self.permit and not _CODE.fullmatch(self.reason):
            raise FrameError(
                f"beam frame: reason expected a hold reason code ([a-z][a-z0-9_]*, at most 32) "
                f"without a permit, found {self.reason!r}"
            )


@dataclass(frozen=True, slots=True)
class ActuatorFrame:
    """What the actuator applies, actuator → central (pipe ``actuator``), after each command
    it handled and each change of its state.

    Attributes
    ----------
    state : one of :data:`ACTUATOR_STATES` (``track``: applying central's commands)
    inlet_mA, outlet_mA : float or None, mA, the driver currents the backend last
        acknowledged as applied (None: unknown, e.g. the myRIO link is down)
    reason : '' or why the actuator is not applying central's commands (fault, e-stop, …)
    cmd_inlet_mA, cmd_outlet_mA : float or None, mA, the currents the actuator asked the
        backend for (after its limits and slew limit); None when not sent (optional on the wire)
    """

    src: str
    seq: int
    t_send: float
    state: str
    inlet_mA: float | None
    outlet_mA: float | None
    reason: str = ""
    cmd_inlet_mA: float | None = None
    cmd_outlet_mA: float | None = None
    type: str = field(default="actuator", init=False)

    @property
    def applying(self) -> bool:
        """Whether the actuator says it applies central's commands: state ``track`` and the
        applied currents known."""
        return self.state == "track" and self.inlet_mA is not None and self.outlet_mA is not None


Frame = TrackFrame | CommandFrame | SetpointFrame | BeamFrame | ActuatorFrame


def to_json_dict(frame: Frame) -> dict[str, Any]:
    """The frame as the plain map that goes on the wire (and, as JSON, on the taps)."""
    common = {
        "v": SCHEMA_VERSION,
        "type": frame.type,
        "src": frame.src,
        "seq": frame.seq,
        "t_send": frame.t_send,
    }
    if isinstance(frame, TrackFrame):
        body = {
            "sensor": frame.sensor,
            "t_capture": frame.t_capture,
            "x": list(frame.x),
            "P": [list(r) for r in frame.P],
            "z": frame.z,
            "R": frame.R,
            "K": None if frame.K is None else list(frame.K),
            "state": frame.state,
            "face": None if frame.face is None else list(frame.face),
            "fps": frame.fps,
            "detector": frame.detector,
        }
    elif isinstance(frame, CommandFrame):
        body = {
            "t_capture": frame.t_capture,
            "u_mA": frame.u_mA,
            "mode": frame.mode,
            "beam_hold": frame.beam_hold,
            "ref_mm": frame.ref_mm,
            "est_mm": frame.est_mm,
        }
    elif isinstance(frame, BeamFrame):
        body = {"permit": frame.permit, "reason": frame.reason, "detail": frame.detail}
    elif isinstance(frame, ActuatorFrame):
        body = {
            "state": frame.state,
            "inlet_mA": frame.inlet_mA,
            "outlet_mA": frame.outlet_mA,
            "reason": frame.reason,
            "cmd_inlet_mA": frame.cmd_inlet_mA,
            "cmd_outlet_mA": frame.cmd_outlet_mA,
        }
    else:  # only the form given goes on the wire
        body = {"ref_mm": frame.ref_mm} if frame.by_mm is None else {"by_mm": frame.by_mm}
    return common | body
