"""Central's side of the beam interlock: the ``actuator`` pipe in, the e-stop flag, the
``beam`` pipe out (the I/O around :func:`~.gate.health.beam_permit`).

Owned by the process loop (:mod:`.loop`), once per control tick::

    drain_actuator(now)        the actuator's frames → ActuatorHealth (newest; future refused)
    check_estop()              one lstat of <fifo-dir>/estop (read only when it appears)
    permit_for(tick, now, …)   e-stop, then the actuator, then the tick's own hold
    send_beam(permit)          one ``beam`` frame, every tick

Central never removes the e-stop flag.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

from ..estop import flag_present, read_flag
from ..pipes import FifoReader, FifoWriter, pipe_path
from ..wire import ActuatorFrame, BeamFrame
from .core import Tick
from .gate.health import ActuatorHealth, Permit, beam_permit

__all__ = ["ACTUATOR_PIPE", "BEAM_PIPE", "Interlock"]

log = logging.getLogger(__name__)

#: the actuator's pipe (what it applies) and the interlock's (the beam permit)
ACTUATOR_PIPE = "actuator"
BEAM_PIPE = "beam"


class Interlock:
    """The beam permit's inputs and output for a central with pipes in ``fifo_dir``.

    ``health`` judges the actuator's frames (:func:`~.build.build_actuator_health`); ``src``
    is the frames' source name (central's).
    """

    def __init__(
        self,
        fifo_dir: str | os.PathLike,
        health: ActuatorHealth,
        *,
        src: str,
        group: str | None,
    ) -> None:
        self.fifo_dir = fifo_dir
        self.src = src
        self.reader = FifoReader(pipe_path(fifo_dir, ACTUATOR_PIPE), group=group)
        self.writer = FifoWriter(pipe_path(fifo_dir, BEAM_PIPE), group=group)
        self.actuator = health
        self.frames = 0
        self.foreign = 0  # frames of another type on the actuator pipe
        self.estop = ""  # the e-stop in words while its flag exists
        self.permit: Permit | None = None

    def drain_actuator(self, now: float) -> None:
        """What the actuator applies (the newest frame counts; one from the future is refused)."""
        for f in self.reader.read():
            if not isinstance(f, ActuatorFrame):
                self.foreign += 1
                continue
            self.frames += 1
            self.actuator.add(f, now)

    def check_estop(self) -> str:
        """The e-stop in words while its flag exists, else '' (logged when it changes)."""
        if not flag_present(self.fifo_dir):
            if self.estop:
                log.warning("e-stop cleared")
            self.estop = ""
            return ""
        if not self.estop:
            flag = read_flag(self.fifo_dir)
            self.estop = (
                "e-stop flag present" if flag is None else f"e-stop ({flag.mode}) by {flag.by}"
            )[:200]
            log.error("%s: beam held, valves held, until `fusion-svc estop --clear`", self.estop)
        return self.estop

    def permit_for(self, tick: Tick, now: float, *, delivered: bool) -> Permit:
        """The beam permit for ``tick`` at ``now``: e-stop, actuator, the tick's own hold.
        ``delivered``: whether central's latest command reached the command pipe."""
        return beam_permit(
            tick_hold=tick.beam_hold,
            tick_code=tick.code,
            tick_reason=tick.reason,
            actuator=self.actuator.problem(now, delivered=delivered),
            estop=self.estop,
        )

    def send_beam(self, permit: Permit) -> None:
        """One ``beam`` frame (logged when the permit or its reason changes)."""
        self.writer.send(
            BeamFrame(
                src=self.src,
                seq=self.writer.next_seq,
                t_send=time.monotonic(),
                permit=permit.permit,
                reason=permit.reason,
                detail=permit.detail,
            )
        )
        last = self.permit
        if last is None or (last.permit, last.reason) != (permit.permit, permit.reason):
            if permit.permit:
                log.info("beam permit given")
            else:
                log.warning("beam held (%s): %s", permit.reason, permit.detail)
        self.permit = permit

    def status_fields(self, now: float) -> dict[str, Any]:
        """The status file's fields of the interlock (built only when the file is due)."""
        p, f = self.permit, self.actuator.newest
        return {
            "permit": None if p is None else p.permit,
            "beam_reason": None if p is None else p.reason,
            "beam_detail": None if p is None else p.detail,
            "estop": self.estop or None,
            "beam_sent": self.writer.sent,
            "beam_dropped": self.writer.dropped,
            "beam_unconnected": self.writer.unconnected,
            "actuator": {
                "frames": self.frames,
                "foreign": self.foreign,
                "refused": self.actuator.refused,
                "state": None if f is None else f.state,
                "inlet_mA": None if f is None else f.inlet_mA,
                "outlet_mA": None if f is None else f.outlet_mA,
                "reason": None if f is None else f.reason,
                "age_ms": None if f is None else round((now - f.t_send) * 1000.0, 1),
            },
        }

    def close(self) -> None:
        self.writer.close()
        self.reader.close()
