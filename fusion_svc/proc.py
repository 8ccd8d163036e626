"""Process plumbing shared by every loop: stop flag from signals, parent watch, logging setup.

Signal handlers only set a flag (STYLE rule 6); loops poll :meth:`Lifecycle.should_stop`.
A child whose parent vanished stops too: the parent pid is remembered at start, and on Linux
``PR_SET_PDEATHSIG`` also sends SIGTERM when the parent dies.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys

__all__ = ["Lifecycle", "setup_logging"]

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
