"""Who may view the console and who may act on it.

The rules (issue 15):

- The console binds to loopback by default (``127.0.0.1:8800``).
- Every action needs the token. It is generated at start into ``<fifo-dir>/console.token``
  (``0600``, replaced at each start, removed at a clean stop), or read from a configured file
  (``--token-file``), which must be a regular file of this user with no group/other
  permissions. An action presents it in a header (``Authorization: Bearer T`` or
  ``X-Console-Token: T``), never in a cookie, so another web page cannot act through the
  operator's browser. No token: 401; a wrong one: 403.
- Viewing (the page, the live stream, ``/metrics``) is open on a loopback address; bound to any
  other address the token is needed for viewing too (a header, the ``fsvc_token`` cookie, or
  ``?token=`` once, which sets that cookie). ``/healthz`` is always open and says nothing but
  whether the console serves; so is ``/static/`` (the page's code and uPlot, no data).
- On loopback the ``Host`` header must name a loopback host, so a web page elsewhere cannot
  read the live view through DNS rebinding.
- Every action is logged with its origin (:func:`origin`).

Pure functions over plain values; the server passes the request's headers in.
"""

from __future__ import annotations

import contextlib
import hmac
import ipaddress
import os
import secrets
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from ..status import write_atomic

__all__ = [
    "TOKEN_FILE",
    "COOKIE",
    "Access",
    "parse_listen",
    "is_loopback",
    "host_is_loopback",
    "create_token",
    "read_token",
    "remove_token",
    "origin",
]

#: the generated token's file name in the pipe directory
TOKEN_FILE = "console.token"
#: the cookie that carries the token for viewing (never for actions)
COOKIE = "fsvc_token"
_MIN_TOKEN = 16


def parse_listen(spec: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8800`` for IPv6; port 0: any free port) → ``(host, port)``.

    Raises :class:`ConfigError` naming the bad value.
    """
    host, sep, port_s = spec.rpartition(":")
    if not sep or not host:
        raise ConfigError(f"--listen: expected HOST:PORT (e.g. 127.0.0.1:8800), found {spec!r}")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(f"--listen: expected a port number after ':', found {port_s!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"--listen: expected a port in [0, 65535], found {port}")
    return host, port


def is_loopback(host: str) -> bool:
    """Whether a bind address is loopback only (``127.0.0.0/8``, ``::1``, ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_is_loopback(host_header: str | None) -> bool:
    """Whether an HTTP ``Host`` header (``name[:port]``) names a loopback host."""
    if not host_header:
        return False
    h = host_header.strip()
    if h.startswith("["):  # [::1]:8800
        h = h[1 : h.find("]")] if "]" in h else h
    elif h.count(":") == 1:
        h = h.split(":", 1)[0]
    return is_loopback(h)


def create_token(path: Path) -> str:
    """A new random token, written to ``path`` (``0600``, atomically, never through a link)."""
    token = secrets.token_urlsafe(32)
    write_atomic(path, token + "\n", mode=0o600)
    os.chmod(path, 0o600)  # the mode given to open() is masked by umask
    return token


def read_token(path: Path) -> str:
    """The token in a configured file; :class:`ConfigError` if the file is unsafe or short."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise ConfigError(f"--token-file {path}: does not exist") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"--token-file {path}: expected a regular file (not a link)")
    if st.st_uid != os.geteuid():
        raise ConfigError(
            f"--token-file {path}: owned by uid {st.st_uid}, expected uid {os.geteuid()}"
        )
    if st.st_mode & 0o077:
        raise ConfigError(
            f"--token-file {path}: mode {stat.S_IMODE(st.st_mode):04o} lets others read it; "
            "expected 0600 or 0400"
        )
    token = path.read_text().strip()
    if len(token) < _MIN_TOKEN:
        raise ConfigError(
            f"--token-file {path}: expected a token of at least {_MIN_TOKEN} characters, "
            f"found {len(token)}"
        )
    return token


def _bearer(headers: Mapping[str, str]) -> str | None:
    auth = headers.get("Authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return headers.get("X-Console-Token") or None


@dataclass(frozen=True, slots=True)
class Access:
    """The access rules for one console.

    Attributes
    ----------
    token : str, the secret actions (and, off loopback, viewing) need
    loopback : bool, the console is bound to a loopback address only
    """

    token: str
    loopback: bool

    def _matches(self, presented: str | None) -> bool:
        return presented is not None and hmac.compare_digest(
            presented.encode(), self.token.encode()
        )

    def host_ok(self, host_header: str | None) -> bool:
        """On loopback, the request must name a loopback host (no DNS rebinding)."""
        return not self.loopback or host_is_loopback(host_header)

    def may_view(
        self,
        headers: Mapping[str, str],
        cookies: Mapping[str, str],
        query: Mapping[str, str],
    ) -> bool:
        """Whether the page, the stream and ``/metrics`` may be served."""
        if self.loopback:
            return True
        return any(
            self._matches(t) for t in (_bearer(headers), cookies.get(COOKIE), query.get("token"))
        )

    def action_refusal(self, headers: Mapping[str, str]) -> tuple[int, str] | None:
        """None if an action may run; else ``(HTTP status, reason)``: 401 without a token,
        403 with a wrong one. Cookies never count here."""
        presented = _bearer(headers)
        if not presented:
            return 401, "this action needs the console token (Authorization: Bearer …)"
        if not self._matches(presented):
            return 403, "wrong console token"
        return None


def origin(remote: str | None, headers: Mapping[str, str]) -> str:
    """Who sent a request, for the action log: the peer address, any ``X-Forwarded-For``
    (recorded, not trusted) and the user agent."""
    parts = [remote or "unknown peer"]
    fwd = headers.get("X-Forwarded-For")
    if fwd:
        parts.append(f"forwarded for {fwd[:100]}")
    ua = headers.get("User-Agent")
    if ua:
        parts.append(f"agent {ua[:80]!r}")
    return ", ".join(parts)


def remove_token(path: Path, token: str) -> None:
    """Remove a generated token file at stop, if it still holds our token."""
    with contextlib.suppress(OSError):
        if path.read_text().strip() == token:
            path.unlink()
