"""``fusion-svc central``: the central process — track pipes → fuse → LQG → command pipe.

The loop is thin; the per-tick logic is :class:`~fusion_svc.central.core.CentralCore`::

    wait (select on the track pipes and ``setpoint``, timeout = time to the next tick)
      → drain every readable track pipe into the fuser and the safety gate
      → apply each frame on ``setpoint`` (CentralCore.set_setpoint): accepted, or refused
        (outside the travel, too big a step, stale) — logged and counted, never clipped
    at each tick of a fixed Ts timer (monotonic deadlines t0 + k·Ts: no drift; a tick found
    already past is an overrun, counted, and the missed deadlines are skipped)
      → drain the ``actuator`` pipe (what the actuator applies) into ActuatorHealth
      → the e-stop flag (one lstat): while it exists, a hold tick (CentralCore.hold_for)
      → CentralCore.tick(now) → one command frame on ``command``
      → the beam permit (gate.health.beam_permit: e-stop, actuator, the tick's hold) → one
        ``beam`` frame on ``beam``, every tick (the interlock's fail-safe rule needs them)
    once a second → the status file ``status/central.json``
    on stop (signal, parent gone, --duration) → one final ``hold`` command and a final
      ``beam`` frame without a permit (reason ``stopping``)

Central reads the e-stop flag and never removes it (only ``fusion-svc estop --clear`` does).

Bad frames never stop the loop: the decoder rejects and counts them.
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import re
import select
import time
from typing import Any

import numpy as np

from ..cliargs import add_common
from ..config import SENSORS, Config, load_config
from ..errors import ConfigError, SetpointRefused
from ..pipes import FifoReader, FifoWriter, ensure_dir, pipe_path
from ..proc import Lifecycle, settle
from ..status import StatusWriter
from ..wire import CommandFrame, SetpointFrame, TrackFrame
from .build import build_actuator_health, build_core
from .control.base import CONTROLLERS
from .core import CentralCore, Tick
from .frame_clock import FrameClock
from .fusion import METHODS
from .gate.health import Permit, frame_time_problem
from .interlock import ACTUATOR_PIPE, Interlock
from .state_file import StateKeeper

__all__ = ["add_arguments", "run", "build_core", "NAME"]

log = logging.getLogger(__name__)
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")

#: process name (status file, frame ``src``)
NAME = "central"
#: the operators' set-point pipe
SETPOINT_PIPE = "setpoint"
#: a set-point frame sent longer ago than this (or stamped ahead of now by more than the skew)
#: is refused as stale: an operator's request is meant for now, not for whenever it arrives
_SETPOINT_MAX_AGE_S = 1.0
_SETPOINT_SKEW_S = 0.05
#: refused set-points are logged at most this often (each one is counted)
_REFUSAL_LOG_EVERY_S = 5.0
#: how far ahead of central's clock a track frame may be stamped (one clock on one host: only
#: the read-out order of two clock reads separates them), s
_FRAME_SKEW_S = 0.05
#: at start, how long central waits for the actuator's frame (it sends one at least every
#: 0.1 s) to learn what the valves apply before resuming a saved state, s
RESUME_WAIT_S = 0.25


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "--fusion",
        metavar="METHOD",
        default=None,
        help=f"fusion method: {', '.join(METHODS)} (default: central.fusion of the config)",
    )
    p.add_argument(
        "--ref-mm",
        type=float,
        default=None,
        metavar="MM",
        help="absolute reference depth, mm (default: central.ref_mm, else hold the "
        "first fused depth)",
    )
    p.add_argument(
        "--ref-script",
        default="",
        metavar="SPEC",
        help="reference offsets 'T:OFF,T:OFF,...' (s since the first fused estimate"
        " : mm relative to the initial reference; negative = raise)",
    )
    p.add_argument(
        "--controller",
        metavar="NAME",
        default=None,
        choices=CONTROLLERS,
        help=f"controller: {', '.join(CONTROLLERS)} (default: central.controller of the config)",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="MODEL.toml",
        help="design the LQG from this model file (from `sysid fit`; default: "
        "central.model of the config, else the published model)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: run until stopped)",
    )


def _late_ms(late_s: collections.deque[float]) -> dict[str, float | None]:
    """p50/p99/max of the ticks' lateness after their plan, ms (None before any tick)."""
    if not late_s:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(late_s) * 1e3
    return {
        k: round(float(v), 3)
        for k, v in zip(("p50", "p99", "max"), (*np.percentile(a, [50, 99]), a.max()), strict=True)
    }


class _Loop:
    """The process's I/O around a :class:`CentralCore`."""

    def __init__(
        self, core: CentralCore, cfg: Config, fifo_dir: str, *, controller: str | None = None
    ) -> None:
        """``controller``: the controller's name as the core was built with it (default
        ``central.controller``), for the status file and the saved state."""
        group = cfg.pipes.group or None
        self.controller = controller or cfg.central.controller
        ensure_dir(fifo_dir, group=group)
        self.core = core
        self.ts = cfg.central.ts_s
        self.align_s = cfg.central.align_wait_s  # a due tick waits this long for a frame
        self.readers = {
            s: FifoReader(pipe_path(fifo_dir, f"track.{s}"), group=group) for s in SENSORS
        }
        self.writer = FifoWriter(pipe_path(fifo_dir, "command"), group=group)
        self.interlock = Interlock(fifo_dir, build_actuator_health(cfg), src=NAME, group=group)
        self.delivered = False  # whether the latest command reached the command pipe
        self.setpoint_reader = FifoReader(pipe_path(fifo_dir, SETPOINT_PIPE), group=group)
        self.setpoints_accepted = 0
        self.setpoints_refused = 0
        self.setpoint_last_refusal = ""  # the latest refusal's reason
        self.setpoint_last_mm: float | None = None  # the latest accepted set-point
        self._refusal_logged = -math.inf
        self._script_checked = False
        self.status = StatusWriter(fifo_dir, NAME, group=group)
        self.state = StateKeeper(
            fifo_dir, max_age_s=cfg.central.state_max_age_s, controller=self.controller
        )
        self.frames = {s: 0 for s in SENSORS}
        self.foreign = {s: 0 for s in SENSORS} | {SETPOINT_PIPE: 0}
        self.timeout_s = cfg.central.sensor_timeout_s
        self.time_refused = {s: 0 for s in SENSORS}  # frames from the future, or too old
        self._time_refusal_logged = -math.inf
        self.ticks = 0
        self.ticks_on_frame = 0  # ticks that fresh camera frames set off (align_wait_s)
        self.clock = FrameClock(SENSORS, self.ts)  # the cameras' arrivals, for the tick's wait
        # how late each tick ran after its plan (the last awaited frame written, or the end
        # of the wait), s: the loop's own delay (wake-up, contention), not the designed wait
        self.late_s: collections.deque[float] = collections.deque(maxlen=4096)
        self.overruns = 0
        self.last: Tick | None = None
        self._last_reason: tuple = ("", False, "")

    def drain(self, sensor: str, now: float) -> None:
        for f in self.readers[sensor].read():
            if not isinstance(f, TrackFrame) or f.sensor != sensor:
                self.foreign[sensor] += 1  # a command frame, or another camera's, on this pipe
                continue
            why = frame_time_problem(f, now, skew_s=_FRAME_SKEW_S, max_age_s=self.timeout_s)
            if why:  # refused: it never becomes the sensor's "newest"
                self.time_refused[sensor] += 1
                if now - self._time_refusal_logged >= _REFUSAL_LOG_EVERY_S:
                    self._time_refusal_logged = now
                    log.warning(
                        "%s frame from %s refused: %s (%d refused so far)",
                        sensor,
                        f.src,
                        why,
                        self.time_refused[sensor],
                    )
                continue
            self.frames[sensor] += 1
            self.clock.arrive(sensor, now, f.t_send)
            self.core.add(f)

    def drain_setpoints(self, now: float) -> None:
        """Apply each set-point frame now on the pipe, oldest first (relative ones compose)."""
        for f in self.setpoint_reader.read():
            if not isinstance(f, SetpointFrame):
                self.foreign[SETPOINT_PIPE] += 1
                continue
            asked = f"{f.ref_mm:g} mm" if f.by_mm is None else f"{f.by_mm:+g} mm"
            age = now - f.t_send
            if not -_SETPOINT_SKEW_S <= age <= _SETPOINT_MAX_AGE_S:
                self.refuse(
                    now,
                    f"set-point {asked} from {f.src}: stale, sent {age:+.2f} s ago (expected "
                    f"0..{_SETPOINT_MAX_AGE_S:g} s)",
                )
                continue
            try:
                mm = self.core.set_setpoint(now, ref_mm=f.ref_mm, by_mm=f.by_mm)
            except SetpointRefused as exc:
                self.refuse(now, f"set-point {asked} from {f.src} refused: {exc}")
                continue
            self.setpoints_accepted += 1
            self.setpoint_last_mm = mm
            log.info("set-point %s from %s accepted: the set-point is now %g mm", asked, f.src, mm)

    def refuse(self, now: float, reason: str) -> None:
        """Count a refused set-point and log it (rate-limited: a flood must not flood the log)."""
        self.setpoints_refused += 1
        self.setpoint_last_refusal = reason
        if now - self._refusal_logged >= _REFUSAL_LOG_EVERY_S:
            self._refusal_logged = now
            log.warning("%s (%d refused so far)", reason, self.setpoints_refused)

    def check_script(self, now: float) -> None:
        """Once the reference has started: report a script dropped for breaking a limit."""
        if self._script_checked or self.core.reference.t0 is None:
            return
        self._script_checked = True
        if self.core.reference.script_refusal is not None:
            self.refuse(
                now,
                f"--ref-script dropped, the set-point stays the first fused depth: "
                f"{self.core.reference.script_refusal}",
            )

    def send(self, tick: Tick, *, beam_hold: bool) -> None:
        """The command frame of ``tick`` (``beam_hold``: the permit's, which also counts the
        e-stop and the actuator); notes whether it reached the pipe."""
        frame = CommandFrame(
            src=NAME,
            seq=self.writer.next_seq,
            t_send=time.monotonic(),
            t_capture=tick.t_capture,
            u_mA=tick.u_mA,
            mode=tick.mode,
            beam_hold=beam_hold,
            ref_mm=tick.ref_mm,
            est_mm=tick.est_mm,
        )
        self.delivered = self.writer.send(frame)
        # log when the situation changes, not when its numbers do ("silent for 1.20 s" → 1.25)
        key = (tick.mode, tick.beam_hold, _NUMBER.sub("#", tick.reason))
        if key != self._last_reason:
            (log.warning if tick.reason else log.info)(
                "%s", tick.reason or f"mode {tick.mode}: all clear"
            )
            self._last_reason = key

    def write_status(self, now: float, *, force: bool = False, state: str | None = None) -> None:
        """The status file, its fields built only when it is due (or ``force``)."""
        if not (force or self.status.due(now)):
            return
        t = self.last
        self.status.update(
            now,
            force=force,
            state=state or ("starting" if t is None else t.mode),
            controller=self.controller,
            model_gain=self.core.model_gain(),
            model_speed=self.core.model_speed(),
            healthy=[] if t is None or t.decision is None else list(t.decision.healthy),
            beam_hold=None if t is None else t.beam_hold,
            reason="" if t is None else t.reason,
            **self.interlock.status_fields(now),
            fused=None if t is None else CentralCore.fused_summary(t.estimate),
            u_mA=None if t is None else t.u_mA,
            ref_mm=None if t is None else t.ref_mm,
            track_mm=None if t is None else t.track_mm,
            frames=dict(self.frames),
            late_frames=dict(self.core.fuser.late),
            foreign_frames=dict(self.foreign),
            time_refused_frames=dict(self.time_refused),
            rejected={r.name: r.decoder.rejected for r in self._all_readers()},
            garbage_bytes={r.name: r.decoder.garbage_bytes for r in self._all_readers()},
            seq_gaps={r.name: r.seq_gaps for r in self._all_readers()},
            setpoints_accepted=self.setpoints_accepted,
            setpoints_refused=self.setpoints_refused,
            setpoint_last_refusal=self.setpoint_last_refusal,
            setpoint_last_mm=self.setpoint_last_mm,
            commands_sent=self.writer.sent,
            commands_dropped=self.writer.dropped,
            commands_unconnected=self.writer.unconnected,
            resumed=self.state.resumed,
            state_file_errors=self.state.errors,
            ticks=self.ticks,
            ticks_on_frame=self.ticks_on_frame,
            tick_late_ms=_late_ms(self.late_s),
            tick_overruns=self.overruns,
            disagreement_test=None
            if self.core.disagreement is None
            else self.core.disagreement.name,
            disagreement_cusum=self.core.last_disagreement,
            disagreement_cross=self.core.last_cross,
            **self.core.fuser.diagnostics(),
        )

    def _all_readers(self) -> tuple[FifoReader, ...]:
        return (*self.readers.values(), self.setpoint_reader, self.interlock.reader)

    def applied_now(self, until: float) -> float | None:
        """The signed current (mA) the actuator's newest frame says it applies, waiting for
        one until ``until`` (monotonic s); None when none came, or it did not know."""
        while True:
            self.interlock.drain_actuator(time.monotonic())
            f = self.interlock.actuator.newest
            if f is not None and time.monotonic() - f.t_send <= RESUME_WAIT_S:
                if f.inlet_mA is None or f.outlet_mA is None:
                    return None
                return f.inlet_mA - f.outlet_mA
            left = until - time.monotonic()
            if left <= 0:
                return None
            select.select([self.interlock.reader], [], [], left)

    def run(self, life: Lifecycle, duration: float | None) -> int:
        t0 = time.monotonic()
        end = math.inf if duration is None else t0 + duration
        fds = {r.fileno(): s for s, r in self.readers.items()}
        fds[self.setpoint_reader.fileno()] = SETPOINT_PIPE
        fds[self.interlock.reader.fileno()] = ACTUATOR_PIPE
        self.state.resume(self.core, t0, applied_mA=lambda: self.applied_now(t0 + RESUME_WAIT_S))
        try:  # the ticks' phase starts after any wait for the actuator (no overruns for it)
            self._loop(life, time.monotonic(), end, fds)
        finally:  # whatever happened, the actuator gets a final hold and the pipes are closed
            self.stop()
        return 0

    def control_tick(self, now: float, *, t_grid: float | None = None) -> Tick:
        """One control tick at ``now`` (s): the newest frames in, the tick (the e-stop's hold,
        the actuator's, or the core's own), the command and the beam frame out."""
        for s in SENSORS:
            self.drain(s, now)
        lock = self.interlock
        lock.drain_actuator(now)
        estop = lock.check_estop()
        forced = lock.actuator.forced(now)
        if estop:
            tick = self.core.hold_for(now, "estop", estop)
        elif forced:  # the valves are not ours to move: the controller holds too
            tick = self.core.hold_for(now, "actuator", forced)
        else:
            tick = self.core.tick(now, t_grid=t_grid)
        self.send(tick, beam_hold=not lock.permit_for(tick, now, delivered=self.delivered).permit)
        lock.send_beam(lock.permit_for(tick, now, delivered=self.delivered))  # this delivery
        self.last = tick
        self.state.save(now, tick, self.core)
        self.ticks += 1
        self.check_script(now)
        return tick

    def _wait(self, fds: dict[int, str], timeout: float) -> None:
        """Wait up to ``timeout`` s for any pipe and drain what came in."""
        readable, _, _ = select.select(list(fds), [], [], max(0.0, timeout))
        for fd in readable:
            if fds[fd] == SETPOINT_PIPE:
                self.drain_setpoints(time.monotonic())
            elif fds[fd] == ACTUATOR_PIPE:
                self.interlock.drain_actuator(time.monotonic())
            else:
                self.drain(fds[fd], time.monotonic())

    def _loop(self, life: Lifecycle, t0: float, end: float, fds: dict[int, str]) -> None:
        """Tick ``k`` is due at ``t0 + k·Ts``. Once due, it waits up to ``align_s`` for new
        camera frames and runs as soon as they are in (:meth:`FrameClock.ready`), so the
        command goes out on the newest estimate (the wait for the tick shrinks to the
        wake-up); without them by then it runs anyway. The grid stays: the period is ``Ts``
        on average, each tick late by at most ``align_s`` (≤ Ts/2: never an overrun)."""
        k = 1
        while not life.should_stop():
            now = time.monotonic()
            if now >= end:
                break
            deadline = t0 + k * self.ts
            if now < deadline:
                self._wait(fds, min(deadline, end) - now)
                continue
            late = deadline + self.align_s  # the latest the tick may run
            ready = self.clock.ready(deadline, now, late) if self.align_s > 0 else None  # 0: grid
            if ready is None and now < late:
                self._wait(fds, min(late, end) - now)
                continue
            self.ticks_on_frame += ready is not None
            self.late_s.append(now - (late if ready is None else ready))
            self.control_tick(now, t_grid=deadline)
            missed = int((now - deadline) // self.ts)  # whole periods already lost
            self.overruns += missed
            k += missed + 1
            self.write_status(now)

    def stop(self) -> None:
        now = time.monotonic()
        hold = Tick(
            now,
            "hold",
            True,
            "central stopping",
            0.0,
            0.0 if self.last is None else self.last.ref_mm,
            self.core.last_est_mm,
            now,
            None,
            None,
            None,
            "stopping",
        )
        self.send(hold, beam_hold=True)
        self.interlock.send_beam(Permit(False, "stopping", "central stopping"))
        self.state.forget()  # a deliberate stop: the next central starts afresh
        self.write_status(now, force=True, state="stopped")
        log.info(
            "stopped: %d ticks, %d overruns, %d commands sent, %d dropped",
            self.ticks,
            self.overruns,
            self.writer.sent,
            self.writer.dropped,
        )
        self.writer.close()
        self.interlock.writer.close()
        for r in self._all_readers():
            r.close()


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration: expected > 0 s, found {args.duration!r}")
    core = build_core(
        cfg,
        fusion=args.fusion,
        ref_mm=args.ref_mm,
        ref_script=args.ref_script,
        model_path=args.model,
        controller=args.controller,
    )
    life = Lifecycle()
    loop = _Loop(core, cfg, args.fifo_dir, controller=args.controller)
    info: dict[str, Any] = core.controller.describe()
    log.info(
        "central: fusion %s, controller %s, Ts %g s (a due tick waits up to %g s for a frame), "
        "sensor timeout %g s, closed-loop |z| %s; %s",
        args.fusion or cfg.central.fusion,
        args.controller or cfg.central.controller,
        cfg.central.ts_s,
        cfg.central.align_wait_s,
        cfg.central.sensor_timeout_s,
        [round(math.hypot(*z), 5) for z in info["closed_loop_poles"]],
        {k: v for k, v in info.items() if k != "closed_loop_poles"},
    )
    settle("central")  # priority and gc.freeze() once start-up is done (fusion_svc.proc)
    return loop.run(life, args.duration)
