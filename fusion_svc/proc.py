"""Process plumbing shared by every loop: stop flag from signals, parent watch, logging setup.

Signal handlers only set a flag (STYLE rule 6); loops poll :meth:`Lifecycle.should_stop`.
A child whose parent vanished stops too: the parent pid is remembered at start, and on Linux
``PR_SET_PDEATHSIG`` also sends SIGTERM when the parent dies. A child of the supervisor sets
that first of all, before it loads its configuration or opens a device
(:func:`die_with_parent`, called by ``python -m fusion_svc`` when the supervisor's pid is in
``$FUSION_SVC_PARENT``): a supervisor killed with SIGKILL while a child is still starting
(importing OpenCV, waiting for a camera) leaves no orphan behind.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys

__all__ = ["PARENT_ENV", "Lifecycle", "setup_logging", "die_with_parent", "set_pdeathsig"]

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
