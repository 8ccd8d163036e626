"""``fusion-svc actuator``: the command pipe → watchdog → valve limits → backend loop.

Commands are applied as soon as they arrive (the latency the report quotes ends here); the
backend ticks on its own period (the sim plant's 0.048 s). No valid command for
``actuator.watchdog_s`` → both valves closed, state ``watchdog``: the watchdog's deadline is
one of the times the loop waits for, so it closes on time even when nothing arrives and the
backend ticks slowly. On stop the valves are left closed.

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
from ..model import load_model
from ..pipes import FifoReader, ensure_dir, pipe_path
from ..proc import Lifecycle, settle
from ..status import StatusWriter
from ..wire import CommandFrame
from .valves import CLOSED, ValveLimits, map_command, slew_limit
from .watchdog import Watchdog

__all__ = ["add_arguments", "run", "make_backend", "FUTURE_SKEW_S"]

log = logging.getLogger(__name__)

FUTURE_SKEW_S = 0.05
"""How far ahead of the actuator's clock a command's ``t_send`` may be, s (one clock on one
host: only scheduling jitter between the stamp and the read); beyond it it is refused."""

_REFUSAL_LOG_EVERY_S = 1.0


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


def make_backend(name: str, cfg: Config, fifo_dir: str | os.PathLike, *, t0: float):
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

    return MyRioClient(cfg.actuator.myrio_host, cfg.actuator.myrio_port)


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
    life = Lifecycle()
    status = StatusWriter(fifo, "actuator")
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
    target = applied = CLOSED  # what the command asks; what the valves have (slew-limited)
    t_applied = t_start  # when `applied` was last set
    last: CommandFrame | None = None  # the newest command applied
    n_applied = 0
    refusals = _Refusals()
    state = "waiting"

    def counters(state: str, valves) -> dict:
        return dict(
            state=state,
            backend=backend.name,
            inlet_mA=valves.inlet_mA,
            outlet_mA=valves.outlet_mA,
            commands_applied=n_applied,
            commands_stale=refusals.counts["stale"],
            commands_future=refusals.counts["future"],
            commands_out_of_order=refusals.counts["out_of_order"],
            rejected=reader.decoder.rejected,
            garbage_bytes=reader.decoder.garbage_bytes,
            seq_gaps=reader.seq_gaps,
            watchdog_trips=watchdog.trips,
            latency_ms={
                "p50": _percentile_ms(latency, 50),
                "p99": _percentile_ms(latency, 99),
                "n": len(latency),
            },
        )

    def set_valves(now: float, *, force: bool) -> None:
        """Move ``applied`` toward ``target`` (slew-limited); to the backend when it changed or
        ``force`` (each command is passed on: the myRIO agent's own watchdog wants them)."""
        nonlocal applied, t_applied
        # the rise since `applied` was set is bounded by the rate over that time (at most one
        # period's worth: a valve left at rest for long does not bank a jump)
        rise = math.inf if math.isinf(slew) else slew * min(now - t_applied, ts)
        valves = slew_limit(target, applied, rise)
        if force or valves != applied:
            applied, t_applied = valves, now
            backend.set_valves(valves, now)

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

    settle("actuator")  # priority and gc.freeze() once start-up is done (fusion_svc.proc)
    try:
        now = t_start
        while not life.should_stop() and now < end:
            wake = min(backend.next_tick, status.next_due, end)
            if watchdog.deadline is not None:
                wake = min(wake, watchdog.deadline)
            if applied != target:  # ramping: step at least once a period
                wake = min(wake, now + ts)
            select.select([reader], [], [], max(0.0, wake - now))
            now = time.monotonic()
            cmd = fresh([f for f in reader.read() if isinstance(f, CommandFrame)], now)
            force = cmd is not None
            if cmd is not None:
                watchdog.feed(now)
                if cmd.mode == "track":  # the controller has taken over
                    backend.start(now)
                target = map_command(cmd.u_mA, cmd.mode, limits, linearise=linearise)
                if cmd.mode == "track":  # capture → applied; a hold has no camera frame
                    latency.append(now - cmd.t_capture)
                n_applied += 1
                last = cmd
                state = cmd.mode
            if watchdog.expired(now) and last is not None and state != "watchdog":
                log.warning(
                    "no valid command for %.0f ms: valves closed (hold)",
                    cfg.actuator.watchdog_s * 1000,
                )
                target = CLOSED
                state = "watchdog"
                force = True
            set_valves(now, force=force)
            backend.tick(now)
            if status.due(now):  # the percentiles cost: only for a file that will be written
                status.update(now, **counters(state, applied))
    finally:
        backend.close()
        status.update(time.monotonic(), force=True, **counters("stopped", CLOSED))
        reader.close()
        log.info("actuator stopped: valves closed")
    return 0
