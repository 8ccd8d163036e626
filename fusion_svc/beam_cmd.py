"""``fusion-svc beam``: the reference interlock consumer of the ``beam`` pipe.

::

    fusion-svc beam --follow                 # print each permit transition, keep running
    fusion-svc beam --wait 60 && echo lost   # wait for a permit, return when it is lost

The fail-safe rule (DESIGN.md): the beam is permitted only while the newest ``beam`` frame
says ``permit = true`` and was sent less than ``--timeout-ms`` (100) ago, ``now − t_send``
on the monotonic clock (one host). No frame, a frame without permit, a stale one, one
stamped in the future (refused and counted), a dead central: hold. At the start there is no
frame yet: hold.

It prints each transition, one line flushed at once (wall time, ``PERMIT`` or ``HOLD
<reason>: <detail>``), for a person, a relay driver or a shell script. Without ``--follow`` it
exits 1 as soon as a permit it had is lost, or when none came within ``--timeout-ms`` (or
``--wait`` s) of its start; ``--duration`` ends it with 0 while permitted. With ``--follow``
it keeps running and printing (exit 0 at ``--duration``). Stopped by a signal it prints
``HOLD stopped`` and exits 1 in either mode: a consumer that no longer watches permits
nothing. This process reads the real pipe: it is *the* interlock reader (``tap/beam`` is the
people's view); run one per pipe directory.

:class:`PermitWatch` is the rule, pure (frames and the time passed in); :func:`run` is the I/O.
"""

from __future__ import annotations

import argparse
import math
import select
import time
from datetime import UTC, datetime

from .cliargs import add_common
from .config import load_config
from .errors import EXIT_FAILURE, EXIT_OK, ConfigError
from .pipes import FifoReader, ensure_dir, pipe_path
from .proc import Lifecycle
from .wire import BeamFrame

__all__ = ["PIPE", "PermitWatch", "add_arguments", "run"]

#: the pipe central writes the permit to
PIPE = "beam"


class PermitWatch:
    """The interlock's fail-safe rule over the frames of the ``beam`` pipe.

    Parameters
    ----------
    timeout_s : float, s, a permit frame is good for this long after its ``t_send``
    skew_s : float, s, a frame stamped further ahead of the clock is refused
    """

    def __init__(self, *, timeout_s: float = 0.1, skew_s: float = 0.05) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: expected > 0 s, found {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.skew_s = float(skew_s)
        self.valid_until = -math.inf  # monotonic s: the newest permit's end
        self.held: tuple[str, str] = ("startup", "no permit frame yet")
        self.frames = 0
        self.refused = 0

    def feed(self, frame: BeamFrame, now: float) -> None:
        """One frame received at ``now`` (s), in pipe order."""
        if frame.t_send - now > self.skew_s:
            self.refused += 1  # it would keep a permit for as long as it lies
            return
        self.frames += 1
        if frame.permit:
            self.valid_until = frame.t_send + self.timeout_s
        else:
            self.valid_until = -math.inf
            self.held = (frame.reason, frame.detail)

    def state(self, now: float) -> tuple[bool, str, str]:
        """``(permit, reason, detail)`` at ``now`` (s)."""
        if now < self.valid_until:
            return True, "", ""
        if self.valid_until > -math.inf:  # the last frame was a permit, now too old
            return False, "timeout", f"no permit frame for {self.timeout_s * 1000:.0f} ms"
        return (False, *self.held)

    @property
    def deadline(self) -> float:
        """When the permit held now runs out, monotonic s (``-inf`` without one)."""
        return self.valid_until


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "--timeout-ms",
        type=float,
        default=100.0,
        metavar="MS",
        help="a permit frame is good for this long after it was sent (default 100 ms: the "
        "interlock contract; shorter is stricter)",
    )
    p.add_argument(
        "--follow",
        action="store_true",
        help="keep running and print every transition (default: exit 1 when the permit is lost)",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=0.0,
        metavar="S",
        help="at the start, wait up to S s for the first permit before exiting 1 (default 0: "
        "exit when none came within the timeout)",
    )
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S s (exit 0)"
    )


def _line(permit: bool, reason: str, detail: str) -> str:
    wall = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    return f"{wall} PERMIT" if permit else f"{wall} HOLD {reason}: {detail}"


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.timeout_ms) and 1 <= args.timeout_ms <= 100):
        raise ConfigError(f"beam: --timeout-ms expected 1..100 ms, found {args.timeout_ms!r}")
    if not (math.isfinite(args.wait) and args.wait >= 0):
        raise ConfigError(f"beam: --wait expected >= 0 s, found {args.wait!r}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"beam: --duration expected > 0 s, found {args.duration!r}")
    group = load_config(args.config).pipes.group or None
    fifo = ensure_dir(args.fifo_dir, group=group)
    watch = PermitWatch(timeout_s=args.timeout_ms / 1000.0)
    life = Lifecycle(watch_parent=False)
    t0 = time.monotonic()
    end = math.inf if args.duration is None else t0 + args.duration
    first_by = t0 + max(watch.timeout_s, args.wait)  # no permit by then: exit (not --follow)
    had_permit = False
    shown: tuple[bool, str, str] | None = None
    with FifoReader(pipe_path(fifo, PIPE), group=group) as reader:
        while not life.should_stop():
            now = time.monotonic()
            state = watch.state(now)
            if state[:2] != (shown[:2] if shown else None):
                print(_line(*state), flush=True)
                shown = state
            if state[0]:
                had_permit = True
            elif not args.follow and (had_permit or now >= first_by):
                return EXIT_FAILURE
            if now >= end:
                return EXIT_OK
            wake = end if args.follow else min(end, first_by)
            if state[0]:
                wake = min(wake, watch.deadline)
            ready, _, _ = select.select([reader], [], [], max(0.0, min(wake, now + 1.0) - now))
            if ready:
                now = time.monotonic()
                for f in reader.read():
                    if isinstance(f, BeamFrame):
                        watch.feed(f, now)
    # stopped by a signal: it no longer watches, which is never a permit
    print(_line(False, "stopped", "the interlock consumer was stopped"), flush=True)
    return EXIT_FAILURE
