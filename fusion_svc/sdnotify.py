"""systemd's notify protocol, the few lines of it the units need (``sd_notify(3)``).

A unit with ``Type=notify`` and ``WatchdogSec=`` gives its process ``$NOTIFY_SOCKET``, a Unix
datagram socket (a path, or an abstract name written with a leading ``@``). The process sends
newline-separated ``KEY=VALUE`` assignments to it:

``READY=1``     start-up is done (systemd holds ``After=`` units until then, and fails the start
                after ``TimeoutStartSec=``);
``WATCHDOG=1``  the process is alive; none for ``WatchdogSec=`` → systemd kills it (SIGABRT) and
                ``Restart=`` applies, as the supervisor does for a child whose heartbeat stops;
``STOPPING=1``  a deliberate stop has begun.

Every process already writes its status file from its main loop once a second (the heartbeat
the supervisor watches); :class:`~fusion_svc.status.StatusWriter` sends ``READY=1`` with the
first write and ``WATCHDOG=1`` with each one, so a loop that stops turning stops both. Without
``$NOTIFY_SOCKET`` (not under systemd, or under ``fusion-svc up``) nothing is sent. A send that
fails is ignored: the heartbeat must never stop a control loop.
"""

from __future__ import annotations

import os
import socket

__all__ = ["Notifier"]


class Notifier:
    """Sends notify messages to ``$NOTIFY_SOCKET`` (read once, at construction).

    Parameters
    ----------
    address : the socket's address (default: ``$NOTIFY_SOCKET``; '' or None: disabled)
    """

    def __init__(self, address: str | None = None) -> None:
        addr = os.environ.get("NOTIFY_SOCKET", "") if address is None else address
        if addr.startswith("@"):  # abstract namespace
            addr = "\0" + addr[1:]
        self.address = addr
        self.sent = 0
        self.errors = 0
        self._ready = False
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        """Whether there is a socket to notify."""
        return bool(self.address)

    def notify(self, message: str) -> bool:
        """Send ``message`` (``"KEY=VALUE\\n…"``); returns whether it was sent."""
        if not self.address:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(message.encode(), self.address)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def heartbeat(self) -> bool:
        """``WATCHDOG=1``, with ``READY=1`` the first time."""
        msg = "WATCHDOG=1" if self._ready else "READY=1\nWATCHDOG=1"
        ok = self.notify(msg)
        self._ready = self._ready or ok
        return ok

    def stopping(self) -> bool:
        """``STOPPING=1``."""
        return self.notify("STOPPING=1")
