"""``fusion-svc actuator``: the command pipe → watchdog → valve limits → backend loop.

Commands are applied as soon as they arrive (the latency the report quotes ends here); the
backend ticks on its own period (the sim plant's 0.048 s). No valid command for
``actuator.watchdog_s`` → both valves closed, state ``watchdog``: the watchdog's deadline is
one of the times the loop waits for, so it closes on time even when nothing arrives and the
backend ticks slowly. On stop the valves are left closed.

What is **applied** is what the backend acknowledged (:attr:`ValveBackend.applied
<fusion_svc.actuator.backend.ValveBackend.applied>`), reported apart from what was commanded,
in the status file (``inlet_mA``/``outlet_mA`` applied, None when unknown;
``cmd_inlet_mA``/``cmd_outlet_mA`` commanded) and on the ``actuator`` pipe to central, one
frame after each command handled and each change of state. A backend fault (its ``fault``, an
exception from it, or a backend that cannot say what it applies) → state ``fault``: valves
driven to safe, retried with backoff (:class:`~fusion_svc.actuator.fault.FaultEpisode`), no
command applied until the backend is back; central holds the beam meanwhile.

E-stop: the flag ``<fifo-dir>/estop`` (:mod:`fusion_svc.estop`) is looked for (one ``lstat``)
on every loop iteration; SIGUSR1 wakes the loop at once (``signal.set_wakeup_fd``) and, with no
flag there yet, makes the actuator write one (``actuator.estop_mode``), so that the e-stop
lasts until a person clears it. While the flag exists: state ``estop``, valves closed
(``hold``) or the outlet open (``vent``, the flag's mode), whatever the commands say. Only
``fusion-svc estop --clear`` ends it; the actuator never removes the flag.

Valid means fresh: a command sent more than ``actuator.max_command_age_s`` ago (one left in
the pipe while the actuator was down) is refused and counted (``commands_stale``), and so is
one stamped more than :data:`FUTURE_SKEW_S` ahead of the actuator's clock
(``commands_future``). Only frames that passed that are ordered, by ``t_send`` alone: one
older than the command applied last from the same ``src`` is refused
(``commands_out_of_order``); ``seq`` plays no part, so a restarted central (``seq`` back to 0,
or a new ``src``) is followed at once, and a bad frame can hold genuine ones back by at most
the skew. A refused frame never changes that state. Valve currents then rise at most
``actuator.max_slew_mA_s`` (:func:`~fusion_svc.actuator.valves.slew_limit`); closing is
immediate.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import os
import select
import time
from collections import deque
from typing import Callable

import numpy as np

from ..cliargs import add_common
from ..config import Config, load_config
from ..errors import ConfigError
from ..estop import flag_present, read_flag, write_flag
from ..model import load_model
from ..pipes import FifoReader, FifoWriter, ensure_dir, pipe_path
from ..proc import Lifecycle, settle
from ..status import StatusWriter
from ..wire import ActuatorFrame, CommandFrame
from .backend import ValveBackend, backend_report
from .fault import FaultEpisode
from .usr1 import Usr1Wakeup
from .valves import CLOSED, ValveCurrents, ValveLimits, map_command, slew_limit
from .watchdog import Watchdog

__all__ = ["add_arguments", "run", "make_backend", "FUTURE_SKEW_S", "NAME", "wire_state"]

log = logging.getLogger(__name__)

FUTURE_SKEW_S = 0.05
"""How far ahead of the actuator's clock a command's ``t_send`` may be, s (one clock on one
host: only scheduling jitter between the stamp and the read); beyond it it is refused."""

HEARTBEAT_S = 0.1
"""The longest the actuator stays silent on its ``actuator`` pipe, s: a frame goes out after
each command, on each change, and at least this often otherwise, so a central that has just
(re)started learns what the valves apply before it sends its first command."""

_REFUSAL_LOG_EVERY_S = 1.0
#: process name (status file, frame ``src``)
NAME = "actuator"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "--backend",
        choices=("sim", "myrio"),
        default=None,
        help="valve backend (default: actuator.backend in the config, 'sim')",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="MODEL.toml",
        help="linearise the valve with this model's identified input map (from `sysid fit`, "
        "a Hammerstein model; default: actuator.model of the config, else none)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: run until SIGTERM/Ctrl-C)",
    )


def make_backend(name: str, cfg: Config, fifo_dir: str | os.PathLike, *, t0: float) -> ValveBackend:
    """The backend called ``name``: ``sim`` (plant + world state) or ``myrio``.

    ``t0`` is the start time, monotonic seconds. The sim plant steps at its model's period,
    which must equal ``actuator.ts_s``.
    """
    if name == "sim":
        # by module name: the actuator imports nothing of the simulated testbed
        sim_backend = importlib.import_module("fusion_svc.sim.backend")
        backend = sim_backend.SimBackend(fifo_dir, cfg.sim, t0=t0)
        if not math.isclose(backend.ts, cfg.actuator.ts_s, rel_tol=1e-6):
            raise ConfigError(
                f"actuator.ts_s = {cfg.actuator.ts_s:g} s: expected the sim "
                f"plant's period {backend.ts:g} s"
            )
        return backend
    from .myrio import MyRioClient

    return MyRioClient(
        cfg.actuator.myrio_host,
        cfg.actuator.myrio_port,
        key_file=cfg.actuator.myrio_key_file,
        ack_timeout_s=cfg.actuator.myrio_ack_timeout_s,
    )


def wire_state(state: str) -> tuple[str, str]:
    """The ``actuator`` frame's state and reason for a loop state: the loop's own states
    (``waiting``, ``watchdog``, ``stopped``) are ``hold`` on the wire, with the reason."""
    return {
        "waiting": ("hold", "waiting for the first valid command"),
        "watchdog": ("hold", "watchdog: no valid command in time, valves closed"),
        "stopped": ("hold", "actuator stopping"),
    }.get(state, (state, ""))


def valve_inverse(path: str) -> Callable[[float], float] | None:
    """The inverse of the valve map of the model at ``path`` ('' → None: no model), or None
    when the model has no input nonlinearity (it is linear: nothing to invert)."""
    if not path:
        return None
    nl = load_model(path).input_nonlinearity
    if nl is None:
        log.info("actuator: model %s has no input map: the valve is not linearised", path)
        return None
    log.info(
        "actuator: linearising the valve with %s's input map (dead band %g mA, saturation %g mA)",
        path,
        nl.dead_band_mA,
        nl.saturation_mA,
    )
    return lambda u: float(nl.inverse(u))


def _percentile_ms(values: deque, q: float) -> float | None:
    return (
        round(float(np.percentile(np.fromiter(values, float), q)) * 1000.0, 2) if values else None
    )


class _Refusals:
    """Counts refused commands by reason; logs them at most once a second (a flood of old or
    future-dated frames must not flood the log)."""

    def __init__(self) -> None:
        self.counts = {"stale": 0, "future": 0, "out_of_order": 0}
        self._unlogged = 0
        self._last_log = -math.inf

    def refuse(self, reason: str, age_s: float, now: float) -> None:
        self.counts[reason] += 1
        self._unlogged += 1
        if now - self._last_log >= _REFUSAL_LOG_EVERY_S:
            log.warning(
                "refused %d command(s), the last %s (now − t_send = %.0f ms): not applied",
                self._unlogged,
                reason.replace("_", " "),
                age_s * 1000.0,
            )
            self._unlogged = 0
            self._last_log = now


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration: expected > 0 s, found {args.duration!r}")
    group = cfg.pipes.group or None
    fifo = ensure_dir(args.fifo_dir, group=group)
    reader = FifoReader(pipe_path(fifo, "command"), group=group)
    out = FifoWriter(pipe_path(fifo, "actuator"), group=group)
    life = Lifecycle()
    status = StatusWriter(fifo, NAME, group=group)
    limits = ValveLimits(cfg.actuator.max_inlet_mA, cfg.actuator.max_outlet_mA)
    linearise = valve_inverse(args.model or cfg.actuator.model)
    watchdog = Watchdog(cfg.actuator.watchdog_s)
    t_start = time.monotonic()
    backend = make_backend(args.backend or cfg.actuator.backend, cfg, fifo, t0=t_start)
    log.info(
        "actuator up: backend %s, watchdog %.0f ms", backend.name, cfg.actuator.watchdog_s * 1000
    )
    end = t_start + args.duration if args.duration else math.inf
    latency: deque[float] = deque(maxlen=50_000)
    max_age = cfg.actuator.max_command_age_s
    slew = cfg.actuator.max_slew_mA_s or math.inf  # 0: off
    ts = cfg.actuator.ts_s
    target = sent = CLOSED  # what the command asks; what the backend was told (slew-limited)
    acked: ValveCurrents | None = CLOSED  # what the backend acknowledged (None: unknown)
    t_sent = t_start  # when `sent` was last set
    last: CommandFrame | None = None  # the newest command applied
    n_applied = n_held = 0
    refusals = _Refusals()
    fault = FaultEpisode()
    estop: str | None = None  # the e-stop's mode while one is in force
    estop_latched = False  # SIGUSR1 with no flag written (the flag could not be written)
    estops = 0
    drive_error: str | None = None  # what the last failed call on the backend raised
    state = "waiting"
    last_wire: tuple = ()
    heartbeat_due = t_start  # an `actuator` frame at least every HEARTBEAT_S, commands or not
    usr1 = Usr1Wakeup()

    def counters(state: str) -> dict:
        return dict(
            state=state,
            backend=backend.name,
            inlet_mA=None if acked is None else acked.inlet_mA,  # applied, as acknowledged
            outlet_mA=None if acked is None else acked.outlet_mA,
            cmd_inlet_mA=sent.inlet_mA,
            cmd_outlet_mA=sent.outlet_mA,
            fault=fault.reason,
            fault_episodes=fault.episodes,
            fault_retries=fault.retries,
            estop=estop,
            estops=estops,
            commands_applied=n_applied,
            commands_held=n_held,
            commands_stale=refusals.counts["stale"],
            commands_future=refusals.counts["future"],
            commands_out_of_order=refusals.counts["out_of_order"],
            rejected=reader.decoder.rejected,
            garbage_bytes=reader.decoder.garbage_bytes,
            seq_gaps=reader.seq_gaps,
            watchdog_trips=watchdog.trips,
            frames_sent=out.sent,
            frames_dropped=out.dropped,
            latency_ms={
                "p50": _percentile_ms(latency, 50),
                "p99": _percentile_ms(latency, 99),
                "n": len(latency),
            },
        )

    def health() -> tuple[ValveCurrents | None, str | None]:
        """What the backend applies and its fault; a failed call on it stays a fault (applied
        unknown) until a call succeeds."""
        if drive_error is not None:
            return None, drive_error
        return backend_report(backend)

    def drive(valves: ValveCurrents, now: float) -> None:
        """Tell the backend; whatever it raises is a fault, never the end of the loop."""
        nonlocal sent, t_sent, acked, drive_error
        sent, t_sent = valves, now
        try:
            backend.set_valves(valves, now)
            drive_error = None
        except Exception as exc:  # a backend failure must close, not crash, the loop
            drive_error = f"backend {backend.name}: {type(exc).__name__}: {exc}"[:200]
        acked, why = health()
        fault.report(why, now)

    def set_valves(now: float, *, force: bool) -> None:
        """Move ``sent`` toward ``target`` (slew-limited); to the backend when it changed or
        ``force`` (each command is passed on: the myRIO agent's own watchdog wants them)."""
        # the rise since `sent` was set is bounded by the rate over that time (at most one
        # period's worth: a valve left at rest for long does not bank a jump)
        rise = math.inf if math.isinf(slew) else slew * min(now - t_sent, ts)
        valves = slew_limit(target, sent, rise)
        if force or valves != sent:
            drive(valves, now)

    def fresh(cmds: list[CommandFrame], now: float) -> CommandFrame | None:
        """The newest command fit to apply, or None; every refusal is counted."""
        best = None
        for cmd in cmds:
            age = now - cmd.t_send
            if age < -FUTURE_SKEW_S:
                refusals.refuse("future", age, now)
            elif not age <= max_age:  # NaN too
                refusals.refuse("stale", age, now)
            else:
                best = cmd
        if best is not None and last is not None and best.src == last.src:
            if best.t_send < last.t_send:
                refusals.refuse("out_of_order", now - best.t_send, now)
                return None
        return best

    def check_estop(now: float, signalled: bool) -> None:
        """The e-stop: on while the flag exists (or SIGUSR1 latched it); only a person
        removing the flag ends it."""
        nonlocal estop, estop_latched, estops
        present = flag_present(fifo)
        if signalled and not present:
            try:
                write_flag(
                    fifo, cfg.actuator.estop_mode, by=f"actuator SIGUSR1 (pid {os.getpid()})"
                )
                present = True
            except OSError as exc:  # it holds anyway, until the actuator is restarted
                estop_latched = True
                log.error("e-stop by SIGUSR1: cannot write the flag (%s): held until restart", exc)
        if present or estop_latched:
            if estop is None or signalled:  # new, or maybe changed (`estop --vent` after it)
                flag = read_flag(fifo, default_mode=cfg.actuator.estop_mode)
                mode = cfg.actuator.estop_mode if flag is None else flag.mode
                if mode == estop:
                    return
                estops += estop is None
                estop = mode
                log.error(
                    "E-STOP (%s) by %s: valves %s until `fusion-svc estop --clear`%s",
                    estop,
                    "SIGUSR1" if flag is None else flag.by,
                    "closed" if estop == "hold" else "venting",
                    f" (flag: {flag.problem})" if flag is not None and flag.problem else "",
                )
        elif estop is not None:
            log.warning("e-stop cleared: commands are applied again")
            estop = None

    def report(now: float, *, force: bool) -> None:
        """One ``actuator`` frame: after each command handled (``force``), on a change, and
        every :data:`HEARTBEAT_S` otherwise."""
        nonlocal last_wire, heartbeat_due
        st, why = wire_state(state)
        if state == "fault":
            why = fault.reason or "backend fault"
        elif state == "estop":
            why = f"e-stop ({estop}) until `fusion-svc estop --clear`"
        key = (st, why, acked, sent)
        if not force and key == last_wire and now < heartbeat_due:
            return
        last_wire, heartbeat_due = key, now + HEARTBEAT_S
        out.send(
            ActuatorFrame(
                src=NAME,
                seq=out.next_seq,
                t_send=time.monotonic(),
                state=st,
                inlet_mA=None if acked is None else acked.inlet_mA,
                outlet_mA=None if acked is None else acked.outlet_mA,
                reason=why[:240],
                cmd_inlet_mA=sent.inlet_mA,
                cmd_outlet_mA=sent.outlet_mA,
            )
        )

    settle("actuator")  # priority and gc.freeze() once start-up is done (fusion_svc.proc)
    try:
        now = t_start
        while not life.should_stop() and now < end:
            wake = min(backend.next_tick, status.next_due, end, fault.retry_at, heartbeat_due)
            if watchdog.deadline is not None:
                wake = min(wake, watchdog.deadline)
            if sent != target:  # ramping: step at least once a period
                wake = min(wake, now + ts)
            select.select([reader, usr1], [], [], max(0.0, wake - now))
            now = time.monotonic()
            check_estop(now, usr1.take())
            cmd = fresh([f for f in reader.read() if isinstance(f, CommandFrame)], now)
            force = cmd is not None
            if cmd is not None:
                watchdog.feed(now)
                last = cmd
                if estop is None and not fault.active:
                    if cmd.mode == "track":  # the controller has taken over
                        backend.start(now)
                        latency.append(now - cmd.t_capture)  # capture → applied
                    target = map_command(cmd.u_mA, cmd.mode, limits, linearise=linearise)
                    n_applied += 1
                    state = cmd.mode
                else:
                    n_held += 1
            if watchdog.expired(now) and last is not None and state not in ("watchdog", "fault"):
                if estop is None:
                    log.warning(
                        "no valid command from central for %.0f ms: both valves closed (hold) "
                        "until the next one. Expected when central stops or restarts; while it "
                        "runs, central is stalled or starved of CPU: see `fusion-svc status`",
                        cfg.actuator.watchdog_s * 1000,
                    )
                    target, state, force = CLOSED, "watchdog", True
            if estop is not None:
                target = map_command(0.0, estop, limits)
                force = force or state != "estop"
                state = "estop"
            elif fault.active:  # to safe now, then only at the retry times (backoff)
                target = CLOSED
                force = state != "fault" or fault.due(now)
                state = "fault"
            elif state == "estop":  # cleared: closed until the next command
                target, state, force = CLOSED, "hold", True
            set_valves(now, force=force)
            try:
                backend.tick(now)
            except Exception as exc:  # as for set_valves: a fault, not the end of the loop
                drive_error = f"backend {backend.name}: {type(exc).__name__}: {exc}"[:200]
            acked, why = health()
            if fault.report(why, now) and estop is None and state != "fault":
                target, state = CLOSED, "fault"  # found now: to safe at once
                drive(CLOSED, now)
            elif not fault.active and state == "fault":  # back: closed until the next command
                target, state = CLOSED, "hold"
            report(now, force=cmd is not None)
            if status.due(now):  # the percentiles cost: only for a file that will be written
                status.update(now, **counters(state))
    finally:
        usr1.close()
        try:
            backend.close()
        finally:
            acked, sent = backend_report(backend)[0], CLOSED
            state = "stopped"
            report(time.monotonic(), force=True)
            status.update(time.monotonic(), force=True, **counters("stopped"))
            reader.close()
            out.close()
            log.info("actuator stopped: valves closed")
    return 0
