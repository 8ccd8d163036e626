"""Process plumbing shared by every loop: stop flag from signals, parent watch, logging setup,
and :func:`settle`, which the control path's processes call once their start-up is done.

Signal handlers only set a flag (STYLE rule 6); loops poll :meth:`Lifecycle.should_stop`.
A child whose parent vanished stops too: the parent pid is remembered at start, and on Linux
``PR_SET_PDEATHSIG`` also sends SIGTERM when the parent dies. A child of the supervisor sets
that first of all, before it loads its configuration or opens a device
(:func:`die_with_parent`, called by ``python -m fusion_svc`` when the supervisor's pid is in
``$FUSION_SVC_PARENT``): a supervisor killed with SIGKILL while a child is still starting
(importing OpenCV, waiting for a camera) leaves no orphan behind.

:func:`settle` (central and the actuator, after start-up): the loop keeps its period on a busy
machine only if the scheduler prefers it and the garbage collector does not stop it for long.

- **priority**: the real-time policy ``SCHED_FIFO`` at :data:`RT_PRIORITY` where permitted
  (root, ``CAP_SYS_NICE``, or ``LimitRTPRIO=`` in the unit): a woken tick then preempts any
  CPU-bound job at once instead of waiting for its time slice. Both loops sleep in ``select``
  between ticks and use a few % of a core; should one spin, the kernel's real-time throttling
  (``sched_rt_runtime_us``, 95 % by default) still leaves the machine to the rest. A process
  already given a real-time policy (systemd's ``CPUSchedulingPolicy=``) keeps it. Where
  ``SCHED_FIFO`` is refused: the nice value :data:`NICE` (more CPU share under CFS), where that
  is refused too: the current priority, said once in the log.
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

__all__ = [
    "PARENT_ENV",
    "Lifecycle",
    "setup_logging",
    "die_with_parent",
    "set_pdeathsig",
    "settle",
    "raise_priority",
    "freeze_gc",
    "NICE",
    "RT_PRIORITY",
]

#: SCHED_FIFO priority per process (1..99; the actuator, last before the valves, above central)
RT_PRIORITY = {"actuator": 20, "central": 10}
#: nice value per process where SCHED_FIFO is refused (lower: more CPU share)
NICE = {"actuator": -10, "central": -8}

log = logging.getLogger(__name__)
_PR_SET_PDEATHSIG = 1
#: the supervisor's pid, in the environment of each child it starts
PARENT_ENV = "FUSION_SVC_PARENT"


def set_pdeathsig(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent (thread) dies
    (``prctl(PR_SET_PDEATHSIG)``, Linux only). Returns whether it was set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):  # best effort; Lifecycle's ppid check still works
        return False


def die_with_parent() -> None:
    """In a child of the supervisor (``$FUSION_SVC_PARENT`` holds its pid): SIGTERM on the
    parent's death, and if the parent is already gone (it died between the fork and this
    call, so no signal will come), exit now. Elsewhere: nothing."""
    want = os.environ.pop(PARENT_ENV, "")  # for this process only, not for its own children
    if not want.isdigit():
        return
    set_pdeathsig(signal.SIGTERM)
    if os.getppid() != int(want):
        sys.exit(f"fusion-svc: parent {want} is gone before start-up; exiting")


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
        if watch_parent:
            set_pdeathsig(signal.SIGTERM)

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


def raise_priority(name: str) -> str:
    """Give this process the priority of :data:`RT_PRIORITY` / :data:`NICE` ``[name]`` (see
    the module docstring); what it runs at: ``"fifo:P"``, ``"rr:P"``, ``"nice:N"``."""
    policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
    if policy in (os.SCHED_FIFO, os.SCHED_RR):  # given by the unit file: keep it
        kind = "fifo" if policy == os.SCHED_FIFO else "rr"
        return f"{kind}:{os.sched_getparam(0).sched_priority}"
    rt = RT_PRIORITY.get(name)
    if rt is not None:
        try:
            # RESET_ON_FORK: a child (a subprocess, a test's helper) starts at the normal
            # policy; a real-time policy inherited by a CPU-bound child would starve the box
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(rt))
            return f"fifo:{rt}"
        except PermissionError:
            pass
    want, now = NICE.get(name), os.getpriority(os.PRIO_PROCESS, 0)
    if want is not None and now > want:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, want)
            now = want
        except PermissionError:
            log.info(
                "%s: neither SCHED_FIFO nor nice %d permitted; running at nice %d", name, want, now
            )
    return f"nice:{now}"


def freeze_gc() -> int:
    """``gc.collect()`` then ``gc.freeze()``: the start-up's objects are never scanned again;
    the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def settle(name: str) -> dict[str, str | int]:
    """After start-up of a control-path process: :func:`raise_priority` and :func:`freeze_gc`;
    what was done (logged)."""
    out: dict[str, str | int] = {"priority": raise_priority(name), "gc_frozen": freeze_gc()}
    log.info("%s: settled (priority %s, %d objects frozen out of the gc)", name, *out.values())
    return out
