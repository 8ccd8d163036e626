"""SIGUSR1 for the actuator's loop: the e-stop's "now" (STYLE rule 6: the handler only queues).

:class:`Usr1Wakeup` installs a handler that sets a flag, and ``signal.set_wakeup_fd`` on a
non-blocking pipe whose read end the loop waits on with ``select``: a signal wakes the loop at once,
whatever it is waiting for.
"""

from __future__ import annotations

import os
import signal

__all__ = ["Usr1Wakeup"]


class Usr1Wakeup:
    """SIGUSR1 → a flag, and a byte on a pipe that wakes the loop's ``select`` (STYLE rule 6:
    the handler only queues; the loop acts). Restores the previous handler on :meth:`close`."""

    def __init__(self) -> None:
        self._r, self._w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._got = False
        self._old = signal.signal(signal.SIGUSR1, self._handle)
        self._old_fd = signal.set_wakeup_fd(self._w)

    def _handle(self, signum: int, frame: object) -> None:
        self._got = True

    def fileno(self) -> int:
        return self._r

    def take(self) -> bool:
        """Whether SIGUSR1 came since the last call (the wake-up bytes are drained)."""
        try:
            while os.read(self._r, 512):
                pass
        except BlockingIOError:
            pass
        got, self._got = self._got, False
        return got

    def close(self) -> None:
        signal.set_wakeup_fd(self._old_fd)
        signal.signal(signal.SIGUSR1, self._old)
        os.close(self._r)
        os.close(self._w)
