"""``fusion-svc actuator``: the command pipe → watchdog → valve limits → backend loop.

Commands are applied as soon as they arrive (the latency the report quotes ends here); the
backend ticks on its own period (the sim plant's 0.048 s). No valid command for
``actuator.watchdog_s`` → both valves closed, state ``watchdog``. On stop the valves are left
closed.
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
from ..proc import Lifecycle
from ..status import StatusWriter
from ..wire import CommandFrame
from .valves import CLOSED, ValveLimits, map_command
from .watchdog import Watchdog

__all__ = ["add_arguments", "run", "make_backend"]

log = logging.getLogger(__name__)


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
    applied = CLOSED
    last: CommandFrame | None = None
    n_applied = stale = 0
    state = "waiting"

    def counters(state: str, valves) -> dict:
        return dict(
            state=state,
            backend=backend.name,
            inlet_mA=valves.inlet_mA,
            outlet_mA=valves.outlet_mA,
            commands_applied=n_applied,
            commands_stale=stale,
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

    try:
        now = t_start
        while not life.should_stop() and now < end:
            timeout = max(0.0, min(backend.next_tick, status.next_due, end) - now)
            select.select([reader], [], [], timeout)
            now = time.monotonic()
            cmds = [f for f in reader.read() if isinstance(f, CommandFrame)]
            if cmds:
                cmd = cmds[-1]  # the newest: older ones are already out of date
                if (
                    last is not None
                    and cmd.src == last.src
                    and cmd.seq < last.seq
                    and cmd.t_send < last.t_send
                ):
                    stale += 1
                else:
                    watchdog.feed(now)
                    if cmd.mode == "track":  # the controller has taken over
                        backend.start(now)
                    applied = map_command(cmd.u_mA, cmd.mode, limits, linearise=linearise)
                    backend.set_valves(applied, now)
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
                applied = CLOSED
                backend.set_valves(CLOSED, now)
                state = "watchdog"
            backend.tick(now)
            if status.due(now):  # the percentiles cost: only for a file that will be written
                status.update(now, **counters(state, applied))
    finally:
        backend.close()
        status.update(time.monotonic(), force=True, **counters("stopped", CLOSED))
        reader.close()
        log.info("actuator stopped: valves closed")
    return 0
