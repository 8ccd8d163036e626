"""The track state machine: ``warming_up → tracking ↔ searching → lost``.

A frame is *measured* when a face was found and its depth was valid (and, with a gate, the
measurement was accepted). With ``t₀`` the first frame's capture time, ``t_m`` the last
measured frame's time, ``W = warmup_s`` and ``L = lost_after_s``:

==============  ===========================================  =================================
from            condition (evaluated in this order)           to
==============  ===========================================  =================================
warming_up      ``t − t₀ < W``                                warming_up
any             measured                                      tracking
warming_up,     not measured and ``t_m`` exists and           searching
tracking,       ``t − t_m < L``
searching
any             otherwise (never measured, or ``t − t_m ≥ L``) lost
==============  ===========================================  =================================

So warm-up lasts ``W`` whatever happens (a camera's depth drifts while it warms up, and central
does not fuse ``warming_up`` tracks), a missed frame makes ``searching`` at once, and
``searching`` becomes ``lost`` once no measurement has come for ``L``. ``lost`` leaves only by a
measurement (the tracker then re-initialises its filter).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PHASES", "Phase", "start", "next_phase"]

PHASES = ("warming_up", "tracking", "searching", "lost")


@dataclass(frozen=True, slots=True)
class Phase:
    """state : one of :data:`PHASES`; t_start : s, first frame; t_meas : s, last measured
    frame (None: never)."""

    state: str
    t_start: float
    t_meas: float | None = None


def start(t: float) -> Phase:
    """The phase before the first frame at capture time ``t``."""
    return Phase("warming_up", float(t))


def next_phase(
    p: Phase, t: float, measured: bool, *, warmup_s: float, lost_after_s: float
) -> Phase:
    """The phase after a frame at capture time ``t`` (s), measured or not (see the table)."""
    t_meas = t if measured else p.t_meas
    if t - p.t_start < warmup_s:
        return Phase("warming_up", p.t_start, t_meas)
    if measured:
        return Phase("tracking", p.t_start, t_meas)
    if t_meas is not None and t - t_meas < lost_after_s and p.state != "lost":
        return Phase("searching", p.t_start, t_meas)
    return Phase("lost", p.t_start, t_meas)
