"""``fusion-svc up``: start the set, restart what dies (alone, with backoff), stop in order.

The loop reads like its policy (gunicorn's arbiter, with Supervisor's backoff)::

    wait for a signal or the next tick → handle queued signals → reap dead children
    → restart those whose backoff has passed → write status → repeat

- Children are started with ``subprocess.Popen([sys.executable, "-m", "fusion_svc", ...])``,
  never a bare fork of this interpreter.
- A child counts as "up" once it has lived ``startsecs``; one that dies sooner has failed to
  start, and its restart delay grows (0.25 s, 0.5 s, 1 s … 8 s); after ``max_fails`` failed
  starts in a row it is FATAL. A child that was up restarts at once, but one that dies
  ``max_crashes`` times within ``crash_window_s`` (5 in 60 s), however long each life, is a
  crash loop: FATAL too.
- Liveness: every child rewrites its status file each second; one that has not for
  ``hang_s`` (5 s) is hung, and is killed and restarted like a crashed one; so is one that
  has written no status file ``start_timeout_s`` (30 s) after it was started: generous, as
  the four processes start together and compete for the CPU while they import their
  libraries (on a small, busy machine a tighter limit killed a set that was merely slow, so
  it never started); a child really hung at start is still killed.
- Exit code 0 means the child finished (a finite source ran out): it is not restarted.
- Before anything starts, ``up`` checks the whole configuration as every process will
  (``fusion-svc check-config``, :mod:`fusion_svc.check_config`: the file, central's
  components, the actuator's backend, each tracker's source and the camera library it needs),
  in a process of its own; a problem ends ``up`` with exit 78 and one message, no process
  started.
- Exit code 78 (:data:`~fusion_svc.errors.EXIT_CONFIG`) from a child means "bad config": a
  restart cannot fix it, so it is FATAL at once and, whichever child it is, ``up`` stops the
  set and exits 78 (the choice, documented in the README: a set that runs on without a camera
  it was configured for is the silent failure this avoids). A FATAL crash loop of central
  or the actuator stops the whole set too; that of a tracker leaves the rest running (the
  other camera carries the loop), and with no tracker left the live line, the status file
  and ``fusion-svc status`` say "no camera" (central holds the beam).
- Signal handlers only queue the signal; ``signal.set_wakeup_fd`` wakes the ``select()``.
- Stop: SIGTERM to the trackers, then central, then the actuator (which leaves the valves
  closed), each with a grace period, then SIGKILL; final reap.

Under systemd, the units restart processes and this supervisor is not used (never both).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import math
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, TextIO

from .check_config import PROCESSES, add_set_arguments, default_sources, parse_sources
from .cliargs import add_common
from .config import SENSORS, load_config
from .errors import EXIT_CONFIG
from .pipes import ensure_dir, ensure_fifo, pipe_path, tap_path
from .proc import PARENT_ENV
from .status import StatusWriter, read_status

__all__ = ["ChildSpec", "Supervisor", "default_specs", "add_arguments", "run"]

log = logging.getLogger(__name__)

#: stop order: trackers first, the actuator (valves) last
_STOP_ORDER = ("tracker", "central", "actuator", "")


@dataclass(frozen=True, slots=True)
class ChildSpec:
    """name : status name (``tracker.xbox360`` …); argv : arguments after ``-m fusion_svc``;
    essential : the set cannot run without it (central, actuator)."""

    name: str
    argv: tuple[str, ...]
    essential: bool = False


@dataclass(slots=True)
class _Child:
    spec: ChildSpec
    proc: subprocess.Popen | None = None
    state: str = "starting"  # starting | up | backoff | fatal | exited | stopped
    started_at: float = 0.0
    next_start: float = 0.0
    fails: int = 0
    restarts: int = 0
    last_exit: int | None = None
    log_file: TextIO | None = field(default=None, repr=False)
    deaths: list[float] = field(default_factory=list)  # when it died, within the crash window


def default_specs(
    fifo_dir: str,
    *,
    config: str | None,
    sim: bool,
    central: bool = True,
    sources: dict[str, str] | None = None,
    backend: str | None = None,
    central_args: tuple[str, ...] = (),
) -> list[ChildSpec]:
    """The standard set, in start order: actuator, central, one tracker per sensor."""
    common = ("--fifo-dir", str(fifo_dir)) + (("--config", config) if config else ())
    srcs = default_sources(sim=sim) | (sources or {})
    specs = [
        ChildSpec(
            "actuator",
            ("actuator", "--backend", backend or ("sim" if sim else "myrio")) + common,
            True,
        )
    ]
    if central:
        specs.append(ChildSpec("central", ("central",) + common + tuple(central_args), True))
    for s in SENSORS:
        specs.append(
            ChildSpec(f"tracker.{s}", ("tracker", "--sensor", s, "--source", srcs[s]) + common)
        )
    return specs


class Supervisor:
    """Runs a set of children until stopped.

    Parameters
    ----------
    specs : children, in start order
    fifo_dir : pipe directory (for the supervisor's own status file)
    duration_s : stop after this long (None: until a signal)
    startsecs : a child must live this long to count as started
    max_fails : failed starts in a row before FATAL
    grace_s : SIGTERM → SIGKILL delay when stopping
    hang_s : a running child whose status file is older than this is killed (and restarted)
    start_timeout_s : a child that has written no status file this long after its start is
        killed (and restarted)
    crash_window_s, max_crashes : a child that dies ``max_crashes`` times within
        ``crash_window_s`` is FATAL (a crash loop)
    log_dir : each child's stderr/stdout goes to ``log_dir/NAME.log`` (None: inherited)
    on_tick : called once per loop turn with the supervisor (the demo's hook)
    status_line : print a live one-line status to stderr
    group : ``pipes.group``: the group that may share the status directory (None: none)
    """

    def __init__(
        self,
        specs: list[ChildSpec],
        *,
        fifo_dir: str | os.PathLike,
        duration_s: float | None = None,
        startsecs: float = 3.0,
        max_fails: int = 5,
        grace_s: float = 3.0,
        log_dir: str | os.PathLike | None = None,
        on_tick: Callable[[Supervisor], None] | None = None,
        status_line: bool = True,
        hang_s: float = 5.0,
        start_timeout_s: float = 30.0,
        crash_window_s: float = 60.0,
        max_crashes: int = 5,
        group: str | None = None,
    ) -> None:
        self.children = {s.name: _Child(s) for s in specs}
        self.fifo_dir = Path(fifo_dir)
        self.duration_s = duration_s
        self.startsecs = startsecs
        self.max_fails = max_fails
        self.grace_s = grace_s
        self.log_dir = Path(log_dir) if log_dir else None
        self.on_tick = on_tick
        self.status_line = status_line
        self.hang_s = hang_s
        self.start_timeout_s = start_timeout_s
        self.crash_window_s = crash_window_s
        self.max_crashes = max_crashes
        self._next_heartbeat_check = 0.0
        self._signals: list[int] = []
        self._stopping = False
        self.exit_code = 0
        self.t_start = 0.0
        self.status = StatusWriter(self.fifo_dir, "supervisor", group=group)
        # the children die with this process (fusion_svc.proc.die_with_parent); systemd's
        # notify socket is this process's, not theirs
        self._env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"} | {
            PARENT_ENV: str(os.getpid())
        }
        self._no_camera_said = False

    # ------------------------------------------------------------ signals
    def _queue_signal(self, signum: int, frame: object) -> None:
        self._signals.append(signum)

    def _install_signals(self) -> tuple[int, int]:
        r, w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, self._queue_signal)
        return r, w

    def _handle_signals(self) -> None:
        while self._signals:
            sig = self._signals.pop(0)
            if sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                if not self._stopping:
                    log.info("got %s: stopping the set", signal.Signals(sig).name)
                self._stopping = True
            # SIGCHLD: reaping happens in the loop

    # ------------------------------------------------------------ children
    def _spawn(self, c: _Child, now: float) -> None:
        argv = [sys.executable, "-m", "fusion_svc", *c.spec.argv]
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            if c.log_file is None:
                c.log_file = open(self.log_dir / f"{c.spec.name}.log", "a", buffering=1)
            out = c.log_file
        c.proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, close_fds=True, env=self._env
        )
        c.state = "starting"
        c.started_at = now
        log.info("started %s (pid %d)", c.spec.name, c.proc.pid)

    def _reap(self, now: float) -> None:
        while True:
            try:
                pid, wstatus = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            c = next((c for c in self.children.values() if c.proc and c.proc.pid == pid), None)
            if c is None:
                continue
            code = os.waitstatus_to_exitcode(wstatus)
            c.proc.returncode = code
            c.proc = None
            c.last_exit = code
            self._died(c, code, now)

    def _died(self, c: _Child, code: int, now: float) -> None:
        how = f"exit {code}" if code >= 0 else f"signal {signal.Signals(-code).name}"
        if self._stopping:
            c.state = "stopped"
            return
        if code == EXIT_CONFIG:
            c.state = "fatal"
            where = f" ({self.log_dir / (c.spec.name + '.log')} says which)" if self.log_dir else ""
            log.error(
                "%s: configuration error (exit 78)%s: a restart cannot fix it; stopping the "
                "set. Fix it (`fusion-svc check-config` checks it all) and start again",
                c.spec.name,
                where,
            )
            self.exit_code = EXIT_CONFIG
            self._stopping = True
            return
        elif code == 0:
            c.state = "exited"  # it finished (a finite source ran out): nothing to restart
            log.info("%s exited cleanly; not restarting it", c.spec.name)
        else:
            lived = now - c.started_at
            c.fails = c.fails + 1 if lived < self.startsecs else 0
            c.deaths = [t for t in c.deaths if now - t < self.crash_window_s] + [now]
            if len(c.deaths) >= self.max_crashes:
                c.state = "fatal"
                log.error(
                    "%s died %d times within %.0f s (%s): a crash loop; giving up",
                    c.spec.name,
                    len(c.deaths),
                    self.crash_window_s,
                    how,
                )
            elif c.fails >= self.max_fails:
                c.state = "fatal"
                log.error(
                    "%s died %d times in a row within %.0f s of starting (%s); giving up",
                    c.spec.name,
                    c.fails,
                    self.startsecs,
                    how,
                )
            else:
                delay = min(0.25 * 2 ** (c.fails - 1), 8.0) if c.fails else 0.0
                c.state = "backoff"
                c.next_start = now + delay
                log.warning(
                    "%s died (%s) after %.1f s; restarting in %.2f s",
                    c.spec.name,
                    how,
                    lived,
                    delay,
                )
        if c.state == "fatal" and c.spec.essential:
            log.error("%s is essential: stopping the set", c.spec.name)
            self.exit_code = EXIT_CONFIG if code == EXIT_CONFIG else 1
            self._stopping = True

    def _check_heartbeats(self, now: float) -> None:
        """SIGKILL a child that is running but has not written its status for ``hang_s``
        (a hung camera call, a stuck loop); the normal restart policy then applies."""
        if now < self._next_heartbeat_check:
            return
        self._next_heartbeat_check = now + 1.0
        files = read_status(self.fifo_dir)
        for c in self.children.values():
            st = files.get(c.spec.name)
            if c.proc is None or c.state not in ("starting", "up"):
                continue
            if st is None or st.get("pid") != c.proc.pid:  # no status of its own yet
                if now - c.started_at > self.start_timeout_s:
                    log.error(
                        "%s (pid %d) wrote no status file within %.0f s of its start: killing it",
                        c.spec.name,
                        c.proc.pid,
                        self.start_timeout_s,
                    )
                    with contextlib.suppress(ProcessLookupError):
                        c.proc.kill()
                continue
            if c.state != "up":
                continue
            age = now - float(st.get("t_mono", now))
            if age > self.hang_s:
                log.error(
                    "%s (pid %d) wrote no heartbeat for %.1f s: killing it",
                    c.spec.name,
                    c.proc.pid,
                    age,
                )
                try:
                    c.proc.kill()
                except ProcessLookupError:
                    pass

    @property
    def no_camera(self) -> bool:
        """Every tracker of the set has given up (FATAL) or finished: the set has no camera."""
        trackers = [c for c in self.children.values() if c.spec.name.startswith("tracker.")]
        return bool(trackers) and all(c.state in ("fatal", "exited") for c in trackers)

    def _say_no_camera(self) -> None:
        if self.no_camera and not self._no_camera_said and not self._stopping:
            self._no_camera_said = True
            log.error(
                "NO CAMERA: every tracker has given up (see above); central holds the beam "
                "and the valves. Fix the camera and restart the set"
            )

    def _reconcile(self, now: float) -> None:
        for c in self.children.values():
            if (
                c.state == "starting"
                and c.proc is not None
                and now - c.started_at >= self.startsecs
            ):
                c.state = "up"
            elif c.state == "backoff" and now >= c.next_start:
                c.restarts += 1
                self._spawn(c, now)

    # ------------------------------------------------------------ stop
    def _stop_all(self) -> None:
        for prefix in _STOP_ORDER:
            group = [
                c
                for c in self.children.values()
                if c.proc is not None and c.spec.name.startswith(prefix)
            ]
            for c in group:
                try:
                    c.proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + self.grace_s
            for c in group:
                try:
                    c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    log.warning("%s ignored SIGTERM for %.1f s: SIGKILL", c.spec.name, self.grace_s)
                    c.proc.kill()
                    c.proc.wait()
                c.last_exit = c.proc.returncode
                c.proc = None
                c.state = "stopped"
        self._reap(time.monotonic())
        for c in self.children.values():
            if c.log_file is not None:
                c.log_file.close()
                c.log_file = None

    # ------------------------------------------------------------ loop
    def table(self) -> dict[str, dict]:
        return {
            n: {
                "pid": c.proc.pid if c.proc else None,
                "state": c.state,
                "restarts": c.restarts,
                "last_exit": c.last_exit,
            }
            for n, c in self.children.items()
        }

    def _write_status(self, now: float, *, force: bool = False, state: str | None = None) -> None:
        """The supervisor's status file (``state``: instead of running/stopping, e.g. the last
        file's ``stopped``)."""
        if not (force or self.status.due(now)):  # the loop turns at 10 Hz, the file is 1 Hz
            return
        self.status.update(
            now,
            force=force,
            state=state or ("stopping" if self._stopping else "running"),
            no_camera=self.no_camera,
            restarts={n: c.restarts for n, c in self.children.items()},
            children=self.table(),
        )

    def _print_line(self, now: float) -> None:
        st = read_status(self.fifo_dir)
        parts = [f"up {now - self.t_start:5.0f}s"] + (["NO CAMERA"] if self.no_camera else [])
        for n, c in self.children.items():
            s = st.get(n, {})
            extra = f" {s['fps']:.0f}fps" if isinstance(s.get("fps"), (int, float)) else ""
            parts.append(f"{n} {c.state}{extra}" + (f" r{c.restarts}" if c.restarts else ""))
        line = " | ".join(parts)
        if sys.stderr.isatty():
            sys.stderr.write("\r" + line[:200].ljust(120))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def run(self) -> int:
        """Start everything, supervise until stopped; returns the exit code."""
        r, w = self._install_signals()
        self.t_start = now = time.monotonic()
        end = now + self.duration_s if self.duration_s else math.inf
        next_line = now
        line_every = 1.0 if sys.stderr.isatty() else 10.0
        try:
            for c in self.children.values():
                self._spawn(c, time.monotonic())
            # at once, not after the first loop: `tap`/`status` refuse a directory without one
            self._write_status(time.monotonic(), force=True)
            while not self._stopping:
                try:
                    select.select([r], [], [], 0.1)
                except InterruptedError:
                    pass
                try:
                    while os.read(r, 512):
                        pass
                except OSError as exc:
                    if exc.errno != errno.EAGAIN:
                        raise
                now = time.monotonic()
                self._handle_signals()
                self._reap(now)
                self._reconcile(now)
                self._say_no_camera()
                self._check_heartbeats(now)
                self._write_status(now)
                if self.on_tick is not None:
                    self.on_tick(self)
                if self.status_line and now >= next_line:
                    self._print_line(now)
                    next_line = now + line_every
                if now >= end:
                    self._stopping = True
        finally:
            self._stopping = True
            if self.status_line and sys.stderr.isatty():
                sys.stderr.write("\n")
            self._stop_all()
            # every child has stopped: the last file says so
            self._write_status(time.monotonic(), force=True, state="stopped")
            signal.set_wakeup_fd(-1)
            os.close(r)
            os.close(w)
        return self.exit_code


def prepare_fifo_dir(fifo_dir: str | os.PathLike, *, group: str | None = None) -> Path:
    """Create the pipe directory with every pipe and tap of the set."""
    d = ensure_dir(fifo_dir, group=group)
    for name in [f"track.{s}" for s in SENSORS] + ["command"]:
        ensure_fifo(pipe_path(d, name), group=group)
        ensure_fifo(tap_path(d, name), group=group)
    return d


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "--sim",
        action="store_true",
        help="simulated testbed: sim cameras and sim plant (default: real devices)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C/SIGTERM)",
    )
    add_set_arguments(p)
    p.add_argument(
        "--no-central",
        action="store_true",
        help="do not start central (for open-loop experiments: sysid run)",
    )
    p.add_argument(
        "--central-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for central (repeatable), e.g. --central-arg=--ref-mm=700",
    )
    p.add_argument("--log-dir", default=None, help="write each child's log to DIR/NAME.log")
    p.add_argument("--quiet", action="store_true", help="no live status line")


def check_first(args: argparse.Namespace) -> int:
    """Run ``fusion-svc check-config`` with ``up``'s options, in a process of its own (what it
    imports, central's numerics and the camera bindings, ~120 MB, stays out of this long-lived
    one; it is the command the systemd units run first, too). Returns its exit code; on a
    problem its one message is already on stderr."""
    argv = [sys.executable, "-m", "fusion_svc", "check-config"]
    argv += ["--config", args.config] if args.config else []
    argv += ["--sim"] if args.sim else []
    argv += ["--backend", args.backend] if args.backend else []
    argv += [f"--source={s}" for s in args.source]
    argv += [f"--central-arg={a}" for a in args.central_arg]
    for n in PROCESSES:
        if n != "central" or not args.no_central:
            argv += ["--only", n]
    out = subprocess.run(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    if out.returncode == 0:
        checked = [ln.removeprefix("ok").strip() for ln in out.stdout.splitlines()]
        log.info("configuration checked: %s", "; ".join(checked))
    elif out.returncode != EXIT_CONFIG:
        log.error("check-config failed (exit %d); not starting the set", out.returncode)
    return out.returncode


def run(args: argparse.Namespace) -> int:
    sources = parse_sources(args.source)  # a bad --source: a usage error, before anything
    # the whole configuration, before anything starts: a problem ends `up` (exit 78)
    code = check_first(args)
    if code != 0:
        return code
    cfg = load_config(args.config)
    fifo = prepare_fifo_dir(args.fifo_dir, group=cfg.pipes.group or None)
    specs = default_specs(
        str(fifo),
        config=args.config,
        sim=args.sim,
        central=not args.no_central,
        sources=sources,
        backend=args.backend,
        central_args=tuple(args.central_arg),
    )
    sup = Supervisor(
        specs,
        fifo_dir=fifo,
        duration_s=args.duration,
        log_dir=args.log_dir,
        status_line=not args.quiet,
        max_crashes=cfg.supervisor.max_crashes,
        crash_window_s=cfg.supervisor.crash_window_s,
        start_timeout_s=cfg.supervisor.start_timeout_s,
        group=cfg.pipes.group or None,
    )
    return sup.run()
