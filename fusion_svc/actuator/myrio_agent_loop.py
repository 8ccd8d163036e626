"""The myRIO agent's loop: authenticated frames in over TCP, C/AO0 and C/AO1 out.

:mod:`fusion_svc.actuator.myrio_agent` is its command line. The wire format, authentication
and replay rule are :mod:`~fusion_svc.actuator.myrio_wire`'s; the security contract is
``docs/myrio-agent.md``. The loop's policy:

- **Outputs safe by default.** Both outputs are 0 mA (valves closed) at start, on exit, when
  the controller's connection ends, releases, is taken over or sends a refused frame, and when
  no valid command has arrived for ``watchdog_s`` (default 0.2 s: with the loop's wake-up
  latency the outputs are safe within 250 ms of the last valid frame). The watchdog's deadline is
  the ``select`` timeout, and every pass of the loop does a bounded amount of work, so no peer
  can starve it.
- **One controller.** The first connection to send a valid command controls the outputs; any
  other is refused (``busy``) until the controller sends ``release``, disconnects, or has been
  silent for ``takeover_s`` (default 5 s, far beyond the watchdog); each change is logged with
  the peer's address.
- **Bounded I/O.** Sockets are non-blocking; a peer holds at most one frame plus one read of
  input, and at most ``max_out`` bytes of unsent acks: a peer that does not read them is
  disconnected. At most ``max_clients`` connections; one that does not authenticate within
  ``auth_timeout_s`` is dropped, and when all are held the oldest of those that have not
  authenticated makes room for a new one (a flood of connections delays the host's, it cannot
  lock it out for good). A bad tag, an impossible length or a full buffer ends the connection;
  an authenticated but refused frame is answered with ``ok = false`` and the reason.
- **Own limits.** Currents beyond the agent's limits, or both valves open, are refused; a rise
  is slew-limited on the agent's clock (closing is immediate).

STATUS: tested over loopback with a recording stand-in for the outputs; not yet run on a myRIO.
"""

from __future__ import annotations

import logging
import os
import selectors
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Protocol

from ..errors import ConfigError
from .myrio_wire import (
    AGENT_TO_HOST,
    HOST_TO_AGENT,
    MAX_FRAME,
    SID_LEN,
    AgentLimits,
    FrameSplitter,
    Refused,
    ReplayGuard,
    parse_currents,
    seal,
)
from .valves import CLOSED, ValveCurrents, slew_limit
from .watchdog import Watchdog

__all__ = ["Outputs", "RecordingOutputs", "AgentSettings", "Agent"]

log = logging.getLogger(__name__)

#: reasons that end a connection: the stream can no longer be trusted or read
_FATAL = ("size", "auth", "buffer")
#: longest dt, s, over which a rise is allowed (a long pause banks no jump): about one command
#: period (0.048 s), so with the default 2500 mA/s one frame opens a valve by at most 125 mA
_SLEW_DT_MAX_S = 0.05
#: the loop wakes at least this often, s, to see ``should_stop``
_POLL_S = 0.1


class Outputs(Protocol):
    """The hardware output stage: C/AO0 (inlet driver) and C/AO1 (outlet driver)."""

    def write(self, c: ValveCurrents) -> None: ...


class RecordingOutputs:
    """A stand-in output stage that records ``(monotonic s, ao0 mA, ao1 mA)`` for each write
    (tests, ``--dry-run``)."""

    def __init__(self, *, echo: bool = False) -> None:
        self.writes: list[tuple[float, float, float]] = []
        self.echo = echo

    def write(self, c: ValveCurrents) -> None:
        self.writes.append((time.monotonic(), c.inlet_mA, c.outlet_mA))
        if self.echo:
            log.info("outputs: AO0 %.1f mA, AO1 %.1f mA", c.inlet_mA, c.outlet_mA)


@dataclass(frozen=True, slots=True)
class AgentSettings:
    """watchdog_s : s, no valid command this long → outputs 0 mA (0.01..1)
    takeover_s : s, silence of the controller after which another may take over (≥ 1)
    window_s : s, the oldest a frame may provably be on arrival (0.01..5)
    auth_timeout_s : s, a connection must authenticate within this
    max_clients : connections held at once (the controller included)
    max_out : bytes of unsent acks one peer may have before it is disconnected
    max_frame : largest frame, bytes
    limits : the agent's current and slew limits
    """

    watchdog_s: float = 0.2
    takeover_s: float = 5.0
    window_s: float = 0.25
    auth_timeout_s: float = 2.0
    max_clients: int = 4
    max_out: int = 8192
    max_frame: int = MAX_FRAME
    limits: AgentLimits = field(default_factory=AgentLimits)

    def __post_init__(self) -> None:
        checks = (
            ("watchdog_s", 0.01 <= self.watchdog_s <= 1.0, "0.01..1 s"),
            ("takeover_s", 1.0 <= self.takeover_s <= 3600.0, "1..3600 s"),
            ("window_s", 0.01 <= self.window_s <= 5.0, "0.01..5 s"),
            ("auth_timeout_s", 0.1 <= self.auth_timeout_s <= 60.0, "0.1..60 s"),
            ("max_clients", 1 <= self.max_clients <= 64, "1..64"),
            ("max_out", 256 <= self.max_out <= 1 << 20, "256..1 MiB"),
            ("max_frame", 64 <= self.max_frame <= 65535, "64..65535 bytes"),
        )
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(
                    f"agent {name}: expected {expected}, found {getattr(self, name)!r}"
                )


@dataclass(eq=False)
class _Peer:
    sock: socket.socket
    addr: str
    splitter: FrameSplitter
    guard: ReplayGuard
    t_open: float
    out: bytearray = field(default_factory=bytearray)
    authed: bool = False
    last_valid: float = 0.0


class _RateLog:
    """One log line per ``key`` per second at most; the rest are counted into the next."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}
        self._held: Counter[str] = Counter()

    def warning(self, key: str, now: float, msg: str, *args: object) -> None:
        if now - self._last.get(key, -1e9) < 1.0:
            self._held[key] += 1
            return
        held, self._held[key] = self._held[key], 0
        self._last[key] = now
        log.warning(
            msg + (" (and %d more like it)" if held else ""), *args, *((held,) if held else ())
        )


class Agent:
    """The agent's loop over a listening socket and an output stage (see the module docstring).

    ``stats`` counts: ``refused.<reason>``, ``dropped``, ``watchdog_trips``, ``takeovers``,
    ``releases``, ``applied``, ``turned_away`` (connections over ``max_clients`` while every
    held one has authenticated), ``evicted`` (unauthenticated ones dropped to make room).
    """

    def __init__(
        self,
        outputs: Outputs,
        sock: socket.socket,
        *,
        key: bytes,
        settings: AgentSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.outputs, self.sock, self.key = outputs, sock, key
        self.s = settings or AgentSettings()
        self.clock = clock
        self.stats: Counter[str] = Counter()
        self.controller: _Peer | None = None
        self.current = CLOSED
        self._t_current = clock()
        self._watchdog = Watchdog(self.s.watchdog_s)
        self._peers: dict[socket.socket, _Peer] = {}
        self._sel = selectors.DefaultSelector()
        self._ratelog = _RateLog()

    # -------------------------------------------------------------- outputs

    def _write(self, c: ValveCurrents, now: float) -> None:
        self.outputs.write(c)
        self.current, self._t_current = c, now

    def _safe(self, now: float, why: str) -> None:
        if self.current != CLOSED:
            log.warning("outputs to 0 mA: %s", why)
        self._write(CLOSED, now)

    # -------------------------------------------------------------- the loop

    def serve(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        """Run until ``should_stop()``; outputs 0 mA on entry and on every way out."""
        self._write(CLOSED, self.clock())
        self.sock.setblocking(False)
        self._sel.register(self.sock, selectors.EVENT_READ)
        try:
            while not should_stop():
                now = self.clock()
                ready = self._sel.select(self._timeout(now))
                # the peers held first, new connections last: a connection flood cannot evict
                # a host whose first frame has already arrived
                for key, mask in ready:
                    if (peer := self._peers.get(key.fileobj)) is not None:  # type: ignore[arg-type]
                        self._service(peer, mask)
                if any(key.fileobj is self.sock for key, _ in ready):
                    self._accept(self.clock())
                now = self.clock()
                if self._watchdog.expired(now) and self.current != CLOSED:
                    self.stats["watchdog_trips"] += 1
                    self._safe(now, f"no valid command for {self.s.watchdog_s * 1000:.0f} ms")
                self._drop_idle(now)
        finally:
            try:
                self._write(CLOSED, self.clock())
            finally:
                for peer in list(self._peers.values()):
                    peer.sock.close()
                self._peers.clear()
                self._sel.close()

    def _timeout(self, now: float) -> float:
        wake = now + _POLL_S
        if (deadline := self._watchdog.deadline) is not None:
            wake = min(wake, deadline)
        for p in self._peers.values():
            if p is not self.controller:
                wake = min(wake, max(p.t_open, p.last_valid) + self.s.auth_timeout_s)
        return max(0.0, wake - now)

    def _service(self, peer: _Peer, mask: int) -> None:
        try:
            if mask & selectors.EVENT_WRITE:
                self._flush(peer)
            if mask & selectors.EVENT_READ and peer.sock in self._peers:
                self._read(peer)
        except Exception:  # noqa: BLE001 - one peer's bug must not stop the loop
            log.exception("peer %s: unexpected error; dropping it", peer.addr)
            self._drop(peer, self.clock(), "unexpected error")

    def _accept(self, now: float) -> None:
        for _ in range(self.s.max_clients + 1):
            try:
                conn, addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. EMFILE: try again on the next pass
                self._ratelog.warning("accept", now, "accept failed (%s)", exc)
                return
            name = f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) else str(addr)
            if len(self._peers) >= self.s.max_clients:
                # a flood of connections without the key must not lock the host out: the
                # oldest one that has not authenticated makes room; key holders are kept
                unauthed = [p for p in self._peers.values() if not p.authed]
                if unauthed:
                    self.stats["evicted"] += 1
                    self._drop(min(unauthed, key=lambda p: p.t_open), now, "evicted: agent full")
            if len(self._peers) >= self.s.max_clients:
                self.stats["turned_away"] += 1
                self._ratelog.warning(
                    "full", now, "connection from %s turned away: %d held", name, len(self._peers)
                )
                conn.close()
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sid = os.urandom(SID_LEN)
            peer = _Peer(
                conn,
                name,
                FrameSplitter(self.key, HOST_TO_AGENT, max_frame=self.s.max_frame),
                ReplayGuard(sid, self.s.window_s),
                t_open=now,
            )
            self._peers[conn] = peer
            self._sel.register(conn, selectors.EVENT_READ)
            log.info("connection from %s", name)
            self._send(peer, {"type": "hello", "v": 1, "sid": sid, "ta": now}, now)

    def _read(self, peer: _Peer) -> None:
        try:
            data = peer.sock.recv(max(1, min(4096, peer.splitter.room)))
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(peer, self.clock(), f"link error ({exc})")
            return
        now = self.clock()
        if not data:
            self._drop(peer, now, "closed by the peer")
            return
        try:
            peer.splitter.feed(data)
            while peer.sock in self._peers and (msg := self._next(peer)) is not None:
                self._frame(peer, msg, self.clock())
        except Refused as r:  # fatal to this stream
            self.stats[f"refused.{r.reason}"] += 1
            self._ratelog.warning(r.reason, now, "peer %s: %s; dropping it", peer.addr, r)
            self._drop(peer, now, f"refused ({r.reason})")

    def _next(self, peer: _Peer) -> dict | None:
        """The next frame, with a parse error answered (the stream stays in step after it)."""
        while True:
            try:
                return peer.splitter.next()
            except Refused as r:
                if r.reason in _FATAL:
                    raise
                peer.authed = True  # the tag was good: the peer has the key
                self._refuse(peer, None, r, self.clock())

    # -------------------------------------------------------------- frames

    def _frame(self, peer: _Peer, msg: dict, now: float) -> None:
        peer.authed = True
        seq = msg.get("seq") if isinstance(msg.get("seq"), int) else 0
        try:
            peer.guard.check(msg, now)
            kind = msg.get("type")
            if kind == "release":
                if peer is self.controller:
                    self.stats["releases"] += 1
                    log.info("controller %s released the outputs", peer.addr)
                    self.controller = None
                    self._safe(now, f"released by {peer.addr}")
            elif kind == "cmd":
                target = parse_currents(msg, self.s.limits)
                if peer is not self.controller:
                    self._claim(peer, now)
                self._apply(target, now)
            else:
                raise Refused("parse", f"type: expected 'cmd' or 'release', found {kind!r}")
        except Refused as r:
            self._refuse(peer, seq, r, now)
            return
        peer.last_valid = now
        self._send(peer, self._ack(peer, seq, ok=True, error="", now=now), now)

    def _claim(self, peer: _Peer, now: float) -> None:
        ctl = self.controller
        if ctl is not None:
            silent = now - ctl.last_valid
            if silent < self.s.takeover_s:
                raise Refused(
                    "busy",
                    f"another controller ({ctl.addr}) is active: takeover after its release or "
                    f"{self.s.takeover_s:g} s of silence (silent {silent:.1f} s)",
                )
            self.stats["takeovers"] += 1
            log.warning(
                "takeover: controller %s silent for %.1f s; %s takes over",
                ctl.addr,
                silent,
                peer.addr,
            )
            self._drop(ctl, now, f"taken over by {peer.addr}")
        self.controller = peer
        log.info("controller is now %s", peer.addr)

    def _apply(self, target: ValveCurrents, now: float) -> None:
        rate = self.s.limits.max_slew_mA_s
        rise = float("inf") if rate == 0 else rate * min(now - self._t_current, _SLEW_DT_MAX_S)
        self._write(slew_limit(target, self.current, max(0.0, rise)), now)
        self._watchdog.feed(now)
        self.stats["applied"] += 1

    def _refuse(self, peer: _Peer, seq: int | None, r: Refused, now: float) -> None:
        self.stats[f"refused.{r.reason}"] += 1
        self._ratelog.warning(r.reason, now, "peer %s: refused: %s", peer.addr, r)
        if peer is self.controller:
            self._safe(now, f"the controller's frame was refused ({r.reason})")
        self._send(peer, self._ack(peer, seq or 0, ok=False, error=str(r)[:200], now=now), now)
        if r.reason == "busy" and peer.sock in self._peers:
            self._drop(peer, now, "refused: another controller is active")

    def _ack(self, peer: _Peer, seq: int, *, ok: bool, error: str, now: float) -> dict:
        return {
            "type": "ack",
            "sid": peer.guard.sid,
            "seq": seq,
            "ok": ok,
            "error": error,
            "ao0_mA": self.current.inlet_mA,
            "ao1_mA": self.current.outlet_mA,
            "ta": now,
            "ctl": peer is self.controller,
        }

    # -------------------------------------------------------------- sending, dropping

    def _send(self, peer: _Peer, msg: dict, now: float) -> None:
        frame = seal(self.key, AGENT_TO_HOST, msg, max_frame=self.s.max_frame)
        if len(peer.out) + len(frame) > self.s.max_out:
            self.stats["refused.not_reading"] += 1
            self._drop(peer, now, f"not reading its acks ({len(peer.out)} bytes unsent)")
            return
        peer.out += frame
        self._flush(peer)

    def _flush(self, peer: _Peer) -> None:
        if peer.sock not in self._peers:
            return
        try:
            while peer.out:
                n = peer.sock.send(peer.out)
                del peer.out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            self._drop(peer, self.clock(), f"link error ({exc})")
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if peer.out else 0)
        if self._sel.get_key(peer.sock).events != events:
            self._sel.modify(peer.sock, events)

    def _drop(self, peer: _Peer, now: float, why: str) -> None:
        if self._peers.pop(peer.sock, None) is None:
            return
        self.stats["dropped"] += 1
        self._sel.unregister(peer.sock)
        peer.sock.close()
        if peer is self.controller:
            self.controller = None
            log.warning("controller %s gone: %s", peer.addr, why)
            self._safe(now, f"controller {peer.addr} gone")
        else:
            log.info("connection from %s closed: %s", peer.addr, why)

    def _drop_idle(self, now: float) -> None:
        for p in list(self._peers.values()):
            if (
                p is not self.controller
                and now - max(p.t_open, p.last_valid) >= self.s.auth_timeout_s
            ):
                why = "idle" if p.authed else "did not authenticate"
                self._drop(p, now, f"{why} within {self.s.auth_timeout_s:g} s")
