"""The myRIO agent link's frames: authenticated, replay-checked, bounded (pure: no I/O, no clock).

One frame on the TCP stream between the host (:class:`~fusion_svc.actuator.myrio.MyRioClient`)
and the agent (:mod:`fusion_svc.actuator.myrio_agent`)::

    n (u16, big-endian) | tag (32 bytes) | body (n - 32 bytes: one msgpack map)
    tag = HMAC-SHA256(key, label | n | body)          n <= max_frame (default 512)

``label`` names the direction (:data:`HOST_TO_AGENT`, :data:`AGENT_TO_HOST`), so a frame
cannot be reflected back to its sender. The tag is checked (:func:`hmac.compare_digest`)
before the body is parsed, so a peer without the key never reaches the parser; the parser is
bounded anyway (:func:`decode_body`: size, lengths and nesting; every failure is a
:class:`Refused`, never another exception).

Replay. The host and the myRIO share no clock, so freshness is proven on the agent's clock
alone. On connect the agent sends ``hello`` with a fresh random session id ``sid`` (16 bytes
from :func:`os.urandom`) and its monotonic time ``ta``; every ack carries a new ``ta``. Each
host frame carries ``sid``, a ``seq`` that must strictly increase within the session, and
``echo``: the newest ``ta`` the host has received. A frame echoing ``ta`` was made after the
agent's clock read ``ta``, so on arrival at agent time ``now`` it is at most ``now − echo``
old; the agent refuses it when that exceeds its window (:class:`ReplayGuard`). A frame from
another session (a recording of an old link) has the wrong ``sid``; a frame replayed within
the session has an old ``seq``; a frame held back and released late has an old ``echo``.

Bodies (maps; unknown keys are ignored):

- agent → host ``hello``: ``type``, ``v`` (1), ``sid`` (bin 16), ``ta`` (s)
- host → agent ``cmd``: ``type``, ``sid``, ``seq`` (int ≥ 1), ``echo`` (s), ``ao0_mA`` (inlet),
  ``ao1_mA`` (outlet); ``release``: ``type``, ``sid``, ``seq``, ``echo`` (give up control)
- agent → host ``ack``: ``type``, ``sid``, ``seq`` (the frame answered), ``ok``, ``error``
  ('' or why refused), ``ao0_mA``, ``ao1_mA`` (what the outputs hold now), ``ta``, ``ctl``
  (whether this connection is the controller)
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import stat
import struct
from dataclasses import dataclass
from typing import Any

import msgpack

from ..errors import ConfigError, FrameError
from .valves import ValveCurrents

__all__ = [
    "HOST_TO_AGENT",
    "AGENT_TO_HOST",
    "TAG_LEN",
    "MAX_FRAME",
    "MIN_KEY_BYTES",
    "SID_LEN",
    "Refused",
    "load_key",
    "write_new_key",
    "seal",
    "FrameSplitter",
    "decode_body",
    "ReplayGuard",
    "AgentLimits",
    "parse_currents",
]

HOST_TO_AGENT = b"fusion-svc myrio v1 host->agent\x00"
AGENT_TO_HOST = b"fusion-svc myrio v1 agent->host\x00"
TAG_LEN = 32
#: largest ``n`` (tag + body), bytes: a command is ~90 bytes
MAX_FRAME = 512
#: shortest key accepted, bytes (the file's content, whitespace stripped)
MIN_KEY_BYTES = 32
SID_LEN = 16
_HEAD = struct.Struct(">H")


class Refused(FrameError):
    """A frame refused by the link. ``reason`` is one of ``size``, ``auth``, ``parse``,
    ``session``, ``replay``, ``stale``, ``limits``, ``busy``, ``buffer``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


# ---------------------------------------------------------------- the key file


def load_key(path: str | os.PathLike) -> bytes:
    """The shared key in ``path``: a regular file owned by this user, mode ``0600`` or stricter
    (no group or other access), holding at least :data:`MIN_KEY_BYTES` bytes (whitespace
    around it is stripped). Raises :class:`ConfigError` naming the path and what is wrong."""
    p = os.fspath(path)
    if not p:
        raise ConfigError("myRIO key file: expected a path, found ''")
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        raise ConfigError(f"myRIO key file {p}: cannot open ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(
                f"myRIO key file {p}: expected a regular file, found mode "
                f"{stat.filemode(st.st_mode)}"
            )
        if st.st_uid != os.geteuid():
            raise ConfigError(
                f"myRIO key file {p}: expected owner uid {os.geteuid()}, found uid {st.st_uid}"
            )
        if st.st_mode & 0o077:
            raise ConfigError(
                f"myRIO key file {p}: expected mode 0600 (no group/other access), "
                f"found {stat.S_IMODE(st.st_mode):04o}: chmod 600 {p}"
            )
        data = os.read(fd, 4096).strip()
    finally:
        os.close(fd)
    if len(data) < MIN_KEY_BYTES:
        raise ConfigError(
            f"myRIO key file {p}: expected >= {MIN_KEY_BYTES} bytes of key, found {len(data)}"
        )
    return data


def write_new_key(path: str | os.PathLike) -> None:
    """Create ``path`` (mode 0600, never overwriting) holding a new random key: 64 hex digits
    (256 bits). Copy the same file to the host and to the myRIO."""
    fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    try:
        os.write(fd, os.urandom(32).hex().encode() + b"\n")
    finally:
        os.close(fd)


# ---------------------------------------------------------------- framing


def _tag(key: bytes, label: bytes, head: bytes, body: bytes) -> bytes:
    return hmac.new(key, label + head + body, hashlib.sha256).digest()


def seal(key: bytes, label: bytes, msg: dict[str, Any], *, max_frame: int = MAX_FRAME) -> bytes:
    """One frame carrying ``msg``; raises :class:`Refused` (``size``) if it is too long."""
    body = msgpack.packb(msg, use_bin_type=True)
    n = TAG_LEN + len(body)
    if n > max_frame:
        raise Refused("size", f"frame: expected <= {max_frame} bytes, found {n}")
    head = _HEAD.pack(n)
    return head + _tag(key, label, head, body) + body


class FrameSplitter:
    """Streaming reader of one direction of a link: :meth:`feed` bytes, then call :meth:`next`
    until it returns None ("not yet"). Half a frame is not an error. Any error is final for the
    stream (an authenticated stream has no resynchronisation): :meth:`next` raises
    :class:`Refused` (``size``: a length outside ``TAG_LEN+2 .. max_frame``; ``auth``: a bad
    tag; ``parse``: a bad body; ``buffer``: more bytes waiting than :attr:`max_buffer`).

    Parameters
    ----------
    key : the shared key
    label : the direction read (:data:`HOST_TO_AGENT` on the agent)
    max_frame : largest ``n`` accepted, bytes
    """

    def __init__(self, key: bytes, label: bytes, *, max_frame: int = MAX_FRAME) -> None:
        self.key, self.label, self.max_frame = key, label, max_frame
        #: bound on the bytes held: one whole frame plus one read's worth
        self.max_buffer = 2 * (_HEAD.size + max_frame) + 4096
        self._buf = bytearray()

    @property
    def room(self) -> int:
        """Bytes :meth:`feed` can take now."""
        return max(0, self.max_buffer - len(self._buf))

    def feed(self, data: bytes) -> None:
        if len(self._buf) + len(data) > self.max_buffer:
            raise Refused("buffer", f"link: more than {self.max_buffer} bytes waiting")
        self._buf += data

    def next(self) -> dict[str, Any] | None:
        """The next authenticated, decoded body, or None when no whole frame is waiting."""
        if len(self._buf) < _HEAD.size:
            return None
        (n,) = _HEAD.unpack_from(self._buf)
        if not TAG_LEN + 2 <= n <= self.max_frame:
            raise Refused(
                "size",
                f"frame: expected a length of {TAG_LEN + 2}..{self.max_frame} bytes, found {n}",
            )
        if len(self._buf) < _HEAD.size + n:
            return None
        frame = bytes(self._buf[: _HEAD.size + n])
        del self._buf[: _HEAD.size + n]
        head, tag, body = frame[:2], frame[2 : 2 + TAG_LEN], frame[2 + TAG_LEN :]
        if not hmac.compare_digest(tag, _tag(self.key, self.label, head, body)):
            raise Refused("auth", "frame: HMAC-SHA256 tag does not match (wrong key or forged)")
        return decode_body(body)


def decode_body(body: bytes, *, max_len: int = 16) -> dict[str, Any]:
    """One msgpack map with string keys, at most ``max_len`` entries per container and no ext
    types; any failure (truncation, extra bytes, nesting too deep, a container too long, a
    non-map) is a :class:`Refused` (``parse``), never another exception."""
    try:
        msg = msgpack.unpackb(
            body,
            raw=False,
            strict_map_key=True,
            max_str_len=256,
            max_bin_len=64,
            max_array_len=max_len,
            max_map_len=max_len,
            max_ext_len=0,
        )
    except Exception as exc:  # noqa: BLE001 - untrusted bytes: every failure is a refusal
        raise Refused(
            "parse", f"frame body: not one bounded msgpack map ({type(exc).__name__})"
        ) from None
    if not isinstance(msg, dict):
        raise Refused("parse", f"frame body: expected a map, found {type(msg).__name__}")
    return msg


# ---------------------------------------------------------------- replay and limits


def _found(v: Any) -> str:
    return f"{v!r:.40} ({type(v).__name__})"


def _number(msg: dict[str, Any], key: str) -> float:
    v = msg.get(key)
    # bool first: Python's bool is an int, msgpack's true/false are not numbers
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise Refused("parse", f"{key}: expected a finite number, found {_found(v)}")
    return float(v)


@dataclass(slots=True)
class ReplayGuard:
    """The agent's replay rule for one session (one connection).

    sid : the session id the agent sent in ``hello``
    window_s : s, the oldest a frame may provably be on arrival (``now − echo``)
    last_seq : the newest ``seq`` accepted (0: none yet)
    """

    sid: bytes
    window_s: float
    last_seq: int = 0

    def check(self, msg: dict[str, Any], now: float) -> int:
        """Accept ``msg`` arriving at agent time ``now`` (s) and return its ``seq``, or raise
        :class:`Refused` (``session``, ``replay``, ``stale``). A refused frame does not advance
        ``last_seq``."""
        if msg.get("sid") != self.sid:
            raise Refused(
                "session",
                "sid: expected this session's id (from hello), found "
                "another: a frame of another session",
            )
        seq = msg.get("seq")
        if isinstance(seq, bool) or not isinstance(seq, int):  # true is an int in Python
            raise Refused("replay", f"seq: expected an integer, found {_found(seq)}")
        if seq <= self.last_seq:
            raise Refused(
                "replay", f"seq: expected > {self.last_seq}, found {seq} (replayed or reordered)"
            )
        echo = _number(msg, "echo")
        age = now - echo
        if not 0.0 <= age <= self.window_s:
            raise Refused(
                "stale",
                f"echo: expected agent time within the last "
                f"{self.window_s * 1000:.0f} ms, found {age * 1000:.0f} ms ago",
            )
        self.last_seq = seq
        return seq


@dataclass(frozen=True, slots=True)
class AgentLimits:
    """The agent's own limits (enforced whatever the host sends).

    max_inlet_mA, max_outlet_mA : mA, largest current accepted on C/AO0, C/AO1 (a command
        beyond is refused, not clamped)
    max_slew_mA_s : mA/s, how fast a current may rise (closing is immediate); 0: no limit. The
        default is above the host's 2000 mA/s (``actuator.max_slew_mA_s``), so it binds only
        on a host that skips its own limit
    """

    max_inlet_mA: float = 190.0
    max_outlet_mA: float = 190.0
    max_slew_mA_s: float = 2500.0

    def __post_init__(self) -> None:
        for name in ("max_inlet_mA", "max_outlet_mA"):
            v = getattr(self, name)
            if not 0 < v <= 1000:
                raise ConfigError(f"{name}: expected 0 < v <= 1000 mA, found {v!r}")
        if not 0 <= self.max_slew_mA_s <= 1e6:
            raise ConfigError(f"max_slew_mA_s: expected 0..1e6 mA/s, found {self.max_slew_mA_s!r}")


def parse_currents(msg: dict[str, Any], limits: AgentLimits) -> ValveCurrents:
    """The currents a ``cmd`` asks for, or :class:`Refused` (``parse``: missing or not a
    finite number; ``limits``: negative, above a limit, or both valves open)."""
    ao0, ao1 = _number(msg, "ao0_mA"), _number(msg, "ao1_mA")
    for name, v, hi in (
        ("ao0_mA", ao0, limits.max_inlet_mA),
        ("ao1_mA", ao1, limits.max_outlet_mA),
    ):
        if not 0.0 <= v <= hi:
            raise Refused("limits", f"{name}: expected 0..{hi:g} mA, found {v:g}")
    if ao0 > 0 and ao1 > 0:
        raise Refused(
            "limits", f"ao0_mA = {ao0:g} and ao1_mA = {ao1:g}: inlet and outlet both open: refused"
        )
    return ValveCurrents(ao0, ao1)
