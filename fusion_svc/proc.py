"""Process plumbing shared by every loop: stop flag from signals, parent watch, logging setup,
and :func:`settle`, which the control path's processes call once their start-up is done.

Signal handlers only set a flag (STYLE rule 6); loops poll :meth:`Lifecycle.should_stop`.
A child whose parent vanished stops too: the parent pid is remembered at start, and on Linux
``PR_SET_PDEATHSIG`` also sends SIGTERM when the parent dies.

:func:`settle` (central and the actuator, after start-up): the loop keeps its period on a busy
machine only if the scheduler prefers it and the garbage collector does not stop it for long.

- **priority**: :data:`NICE` per process (a lower nice value: more CPU share under CFS when a
  CPU-bound job competes); ``os.nice`` lowering the value needs ``CAP_SYS_NICE`` (root or the
  systemd unit's ``Nice=``/``CPUSchedulingPolicy=``), so without it the process runs at its
  current priority and says so once. A real-time policy (``SCHED_FIFO``) is left to the unit
  file: a busy loop at FIFO priority would take a core from everything else.
- **gc.freeze()**: after ``gc.collect()``, every object alive after start-up (modules, config,
  the filters) moves to the permanent generation, so later full collections no longer walk
  them; the tick's own allocations are short-lived and stay in the young generations.
"""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import signal
import sys

__all__ = ["Lifecycle", "setup_logging", "settle", "raise_priority", "freeze_gc", "NICE"]

#: nice value wanted per process (lower: more CPU share); others keep theirs
NICE = {"actuator": -10, "central": -8}

log = logging.getLogger(__name__)
_PR_SET_PDEATHSIG = 1


def setup_logging(name: str, *, verbose: bool = False) -> None:
    """Log to stderr (journald picks it up), one line per record, with the process name."""
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        stream=sys.stderr,
        format=f"%(asctime)s {name}[%(process)d] %(levelname)s %(name)s: %(message)s",
    )


class Lifecycle:
    """Stop flag for a process loop.

    Parameters
    ----------
    watch_parent : stop when the parent process goes away (default True)
    """

    def __init__(self, *, watch_parent: bool = True) -> None:
        self.signal: int | None = None
        self._ppid = os.getppid() if watch_parent else None
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, self._handle)
        if watch_parent and sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
            except (OSError, AttributeError):  # best effort; the ppid check still works
                pass

    def _handle(self, signum: int, frame: object) -> None:
        self.signal = signum

    def should_stop(self) -> bool:
        """True once SIGTERM/SIGINT/SIGHUP arrived or the parent process vanished."""
        if self.signal is not None:
            return True
        if self._ppid is not None and os.getppid() != self._ppid:
            self.signal = signal.SIGTERM
            log.warning("parent process %d is gone; stopping", self._ppid)
            return True
        return False


def raise_priority(name: str) -> int | None:
    """Lower this process's nice value to :data:`NICE` ``[name]``; the nice value it runs at,
    or None where not permitted (logged once, the process goes on at its priority)."""
    want = NICE.get(name)
    now = os.getpriority(os.PRIO_PROCESS, 0)
    if want is None or now <= want:
        return now
    try:
        os.setpriority(os.PRIO_PROCESS, 0, want)
    except PermissionError:
        log.info("%s: nice %d not permitted (needs CAP_SYS_NICE); running at %d", name, want, now)
        return None
    return os.getpriority(os.PRIO_PROCESS, 0)


def freeze_gc() -> int:
    """``gc.collect()`` then ``gc.freeze()``: the start-up's objects are never scanned again;
    the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def settle(name: str) -> dict[str, int | None]:
    """After start-up of a control-path process: :func:`raise_priority` and :func:`freeze_gc`;
    what was done (logged)."""
    out = {"nice": raise_priority(name), "gc_frozen": freeze_gc()}
    log.info("%s: settled (nice %s, %d objects frozen out of the gc)", name, *out.values())
    return out
