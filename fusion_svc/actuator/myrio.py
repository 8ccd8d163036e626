"""The real valve backend: an NI myRIO driving C/AO0 (inlet driver) and C/AO1 (outlet driver).

Two ways:

- a small agent on the myRIO (:mod:`fusion_svc.actuator.myrio_agent`, Python + ``nifpga``)
  reached over TCP: :class:`MyRioClient` sends authenticated, replay-checked frames
  (:mod:`fusion_svc.actuator.myrio_wire`) and reads the agent's acknowledgements without
  blocking. The agent closes both valves when its link goes quiet (its own watchdog), so a dead
  host never leaves a valve open.
- ``nifpga`` from the host: :class:`NiFpgaOutputs` is the same output stage in-process.

Both offer what the actuator loop reads back: ``applied`` (the currents the hardware last
acknowledged, None when unknown) and ``fault`` (why the backend is not applying, None when it
is). Neither raises out of ``set_valves`` or ``tick`` on a link or device error.

STATUS: tested over loopback against the agent with a recording stand-in for its outputs;
not yet run on a myRIO.
"""

from __future__ import annotations

import errno
import logging
import math
import select
import socket
import time
from collections import OrderedDict

from ..errors import ConfigError
from .myrio_wire import (
    AGENT_TO_HOST,
    HOST_TO_AGENT,
    MAX_FRAME,
    SID_LEN,
    FrameSplitter,
    Refused,
    load_key,
    seal,
)
from .valves import CLOSED, ValveCurrents

__all__ = ["MyRioClient", "NiFpgaOutputs", "ma_to_volts"]

log = logging.getLogger(__name__)

#: unacknowledged frames remembered (more means the agent is not answering)
_MAX_UNACKED = 64


def ma_to_volts(current_mA: float, *, volts_per_mA: float, max_volts: float) -> float:
    """Voltage on a myRIO AO pin for a valve-driver current (driver input scale), clamped."""
    return max(0.0, min(current_mA * volts_per_mA, max_volts))


class NiFpgaOutputs:
    """Writes the two AO channels through an open ``nifpga`` session: the agent's output stage,
    and a valve backend in-process (``set_valves``; a register write that returns is the
    acknowledgement, one that raises is a fault, retried on the next command).

    Parameters
    ----------
    session : an object with ``registers[name].write(value)`` (``nifpga.Session``)
    ao0, ao1 : register names of C/AO0 and C/AO1 in the FPGA personality
    volts_per_mA, max_volts : the valve drivers' input scale
    """

    name = "nifpga"

    def __init__(
        self,
        session: object,
        *,
        ao0: str = "C.AO0",
        ao1: str = "C.AO1",
        volts_per_mA: float = 5.0 / 200.0,
        max_volts: float = 5.0,
    ) -> None:
        self.session = session
        self.ao0, self.ao1 = ao0, ao1
        self.volts_per_mA, self.max_volts = volts_per_mA, max_volts
        self._applied: ValveCurrents | None = None
        self._fault: str | None = None

    def write(self, c: ValveCurrents) -> None:
        """Write both channels; raises what the binding raises."""
        regs = self.session.registers  # type: ignore[attr-defined]
        regs[self.ao0].write(
            ma_to_volts(c.inlet_mA, volts_per_mA=self.volts_per_mA, max_volts=self.max_volts)
        )
        regs[self.ao1].write(
            ma_to_volts(c.outlet_mA, volts_per_mA=self.volts_per_mA, max_volts=self.max_volts)
        )

    @property
    def applied(self) -> ValveCurrents | None:
        return self._applied

    @property
    def fault(self) -> str | None:
        return self._fault

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        try:
            self.write(currents)
        except Exception as exc:  # noqa: BLE001 - any binding failure is a fault, not a crash
            self._applied = None
            self._fault = f"nifpga: writing {self.ao0}/{self.ao1} failed ({exc})"
            log.warning("%s", self._fault)
            return
        self._applied, self._fault = currents, None

    def start(self, t: float) -> None:
        """Nothing to do: the real bladder needs no starting."""

    def tick(self, t: float) -> int:
        return 0

    @property
    def next_tick(self) -> float:
        return time.monotonic() + 0.1

    def close(self) -> None:
        self.set_valves(CLOSED, time.monotonic())


def _current(v: object) -> bool:
    """Whether an ack's output current is a finite number of mA (a bool is not)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class MyRioClient:
    """Actuator backend speaking to the myRIO agent over TCP, never blocking.

    The connection is a small state machine advanced by :meth:`set_valves` and :meth:`tick`:
    ``down`` (retry at a growing delay, 0.1 s doubling to 2 s) → ``connecting`` (non-blocking
    connect) → ``hello`` (waiting for the agent's authenticated session id) → ``up``. While up,
    each command and a keep-alive every ``keepalive_s`` (the last currents again, so the agent's
    watchdog and replay window stay fed while the host holds) go out, and acks are read back.

    Parameters
    ----------
    host, port : the agent's address (give an IP address: a host name is resolved on each
        connect attempt by a blocking ``getaddrinfo``)
    key_file : the shared key (mode 0600, owned by this user): ``actuator.myrio_key_file``
    ack_timeout_s : s, a frame unacknowledged this long makes ``applied`` None and ``fault`` say
        so; four times as long drops the link and reconnects
    keepalive_s : s, the longest gap between frames while up (default: 0.08 s, or half of
        ``ack_timeout_s`` if less)
    connect_timeout_s : s, for the connect and the agent's ``hello``
    """

    name = "myrio"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        key_file: str = "",
        ack_timeout_s: float = 0.15,
        keepalive_s: float | None = None,
        connect_timeout_s: float = 1.0,
        max_out: int = 8192,
    ) -> None:
        if not host:
            raise ConfigError("actuator.myrio_host: expected the myRIO agent's address, found ''")
        if not key_file:
            raise ConfigError(
                "actuator.myrio_key_file: expected the path of the key shared with the myRIO "
                "agent, found ''"
            )
        if keepalive_s is None:
            keepalive_s = min(0.08, ack_timeout_s / 2)
        if not 0 < keepalive_s < ack_timeout_s:
            raise ConfigError(
                f"keepalive_s: expected 0 < v < ack_timeout_s ({ack_timeout_s}), "
                f"found {keepalive_s!r}"
            )
        self.key = load_key(key_file)
        self.addr = (host, port)
        self.ack_timeout_s, self.keepalive_s = ack_timeout_s, keepalive_s
        self.connect_timeout_s, self.max_out = connect_timeout_s, max_out
        self.errors = 0
        self.currents = CLOSED  # the last commanded
        self._state = "down"
        self._why = f"link down: not yet connected to {self._where}"
        self._sock: socket.socket | None = None
        self._out = bytearray()
        self._splitter = FrameSplitter(self.key, AGENT_TO_HOST)
        self._sid = b""
        self._echo = 0.0
        self._seq = 0
        self._acked_seq = 0
        self._unacked: OrderedDict[int, float] = OrderedDict()
        self._t_state = self._t_sent = 0.0
        self._retry_at = 0.0
        self._backoff = 0.1
        self._applied: ValveCurrents | None = None
        self._refusal: str | None = None
        self._poll(time.monotonic())

    @property
    def _where(self) -> str:
        return f"{self.addr[0]}:{self.addr[1]}"

    # -------------------------------------------------------------- what the loop reads

    @property
    def applied(self) -> ValveCurrents | None:
        """The currents the agent last acknowledged on its outputs; None while the link is not
        up, this host is not the agent's controller, or a frame has gone unacknowledged for
        more than ``ack_timeout_s``."""
        if self._state != "up" or self._overdue(time.monotonic()):
            return None
        return self._applied

    @property
    def fault(self) -> str | None:
        """Why the backend is not applying (link down, no ack, refused), else None."""
        if self._state != "up":
            return self._why
        late = self._overdue(time.monotonic())
        if late:
            return f"no ack from the myRIO agent at {self._where} for {late * 1000:.0f} ms"
        return self._refusal

    def _overdue(self, t: float) -> float:
        """How long the oldest unacknowledged frame has waited, s, when past the timeout."""
        if not self._unacked:
            return 0.0
        waited = t - next(iter(self._unacked.values()))
        return waited if waited > self.ack_timeout_s else 0.0

    # -------------------------------------------------------------- the backend interface

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        """Send ``currents`` now if the link is up (else they go out once it is)."""
        self.currents = currents
        self._poll(t)
        if self._state == "up":
            self._command(t)

    def start(self, t: float) -> None:
        """Nothing to do: the real bladder needs no starting."""

    def tick(self, t: float) -> int:
        self._poll(t)
        if self._state == "up" and t - self._t_sent >= self.keepalive_s:
            self._command(t)
        return 0

    @property
    def next_tick(self) -> float:
        if self._state == "down":
            return self._retry_at
        if self._state != "up":
            return time.monotonic() + 0.01
        wake = self._t_sent + self.keepalive_s
        if self._unacked:
            wake = min(wake, next(iter(self._unacked.values())) + self.ack_timeout_s)
        return wake

    def close(self) -> None:
        """Close both valves, release the agent and close the link (best effort, ≤ 0.2 s)."""
        t = time.monotonic()
        self.currents = CLOSED
        if self._state == "up" and self._sock is not None:
            self._command(t)
            self._frame({"type": "release"}, t)
            end = t + 0.2
            while self._out and self._sock is not None and time.monotonic() < end:
                select.select([], [self._sock], [], max(0.0, end - time.monotonic()))
                self._flush(time.monotonic())
        self._drop(t, "link closed by the host", retry=False)

    # -------------------------------------------------------------- the state machine

    def _poll(self, t: float) -> None:
        if self._state == "down" and t >= self._retry_at:
            self._connect(t)
        if self._state == "connecting":
            self._finish_connect(t)
        if self._state in ("hello", "up"):
            self._flush(t)
            self._receive(t)
        if self._state == "hello" and t - self._t_state > self.connect_timeout_s:
            self._drop(
                t,
                f"link down: no hello from the agent at {self._where} within "
                f"{self.connect_timeout_s:g} s",
            )
        if self._state == "up" and self._unacked:
            waited = t - next(iter(self._unacked.values()))
            if waited > 4 * self.ack_timeout_s:
                self._drop(t, f"link down: no ack from {self._where} for {waited * 1000:.0f} ms")

    def _connect(self, t: float) -> None:
        try:
            family, kind, proto, _, sockaddr = socket.getaddrinfo(
                self.addr[0], self.addr[1], type=socket.SOCK_STREAM
            )[0]
            sock = socket.socket(family, kind, proto)
        except OSError as exc:
            self._drop(t, f"link down: cannot resolve {self._where} ({exc})")
            return
        sock.setblocking(False)
        err = sock.connect_ex(sockaddr)
        self._sock, self._state, self._t_state = sock, "connecting", t
        if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            self._drop(t, f"link down: cannot connect to {self._where} ({err})")

    def _finish_connect(self, t: float) -> None:
        if self._sock is None:
            return
        _, writable, _ = select.select([], [self._sock], [], 0)
        if not writable:
            if t - self._t_state > self.connect_timeout_s:
                self._drop(t, f"link down: cannot connect to {self._where} (timed out)")
            return
        err = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            self._drop(
                t, f"link down: cannot connect to {self._where} ({errno.errorcode.get(err, err)})"
            )
            return
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._state, self._t_state = "hello", t
        self._why = f"link down: waiting for the agent's hello at {self._where}"

    def _receive(self, t: float) -> None:
        sock = self._sock
        while sock is not None and sock is self._sock:
            try:
                data = sock.recv(max(1, min(4096, self._splitter.room)))
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop(t, f"link down: {self._where} ({exc})")
                return
            if not data:
                self._drop(
                    t,
                    f"link down: the agent at {self._where} closed the link"
                    + (f" ({self._refusal})" if self._refusal else ""),
                )
                return
            try:
                self._splitter.feed(data)
                while (msg := self._splitter.next()) is not None:
                    self._message(msg, t)
            except Refused as r:
                if r.reason == "auth":
                    why = (
                        f"auth refused: a frame from {self._where} failed the HMAC check: the "
                        "agent's key differs from actuator.myrio_key_file"
                    )
                else:
                    why = f"link down: bad frame from {self._where} ({r})"
                self._drop(t, why)
                return

    def _message(self, msg: dict, t: float) -> None:
        kind = msg.get("type")
        if self._state == "hello":
            sid, ta = msg.get("sid"), msg.get("ta")
            if (
                kind != "hello"
                or not isinstance(sid, bytes)
                or len(sid) != SID_LEN
                or not isinstance(ta, float)
            ):
                raise Refused("parse", f"expected the agent's hello, found {kind!r}")
            self._sid, self._echo, self._seq, self._acked_seq = sid, ta, 0, 0
            self._state, self._why, self._backoff = "up", None, 0.1
            self._refusal = None
            log.info("myRIO link up: %s", self._where)
            self._command(t)  # the current command at once
            return
        seq, ta = msg.get("seq"), msg.get("ta")
        if (
            kind != "ack"
            or msg.get("sid") != self._sid
            or not isinstance(seq, int)
            or isinstance(seq, bool)  # a bool is an int to Python, not a sequence number
            or not isinstance(ta, float)
            or not self._acked_seq <= seq <= self._seq
        ):
            self.errors += 1
            log.warning(
                "myRIO agent sent an unexpected frame (type %r, seq %r): ignored", kind, seq
            )
            return
        ao0, ao1 = msg.get("ao0_mA"), msg.get("ao1_mA")
        if msg.get("ctl") is not True:  # the outputs are someone else's (or no one's)
            self._applied = None
        elif _current(ao0) and _current(ao1):
            self._applied = ValveCurrents(float(ao0), float(ao1))
        self._echo = max(self._echo, ta)
        self._acked_seq = seq
        while self._unacked and next(iter(self._unacked)) <= seq:
            self._unacked.popitem(last=False)
        if msg.get("ok") is True:
            self._refusal = None
        else:
            self.errors += 1
            self._refusal = f"agent refused frame {seq}: {msg.get('error')}"
            log.warning("myRIO %s", self._refusal)

    def _command(self, t: float) -> None:
        c = self.currents
        self._frame({"type": "cmd", "ao0_mA": float(c.inlet_mA), "ao1_mA": float(c.outlet_mA)}, t)

    def _frame(self, body: dict, t: float) -> None:
        self._seq += 1
        frame = seal(
            self.key,
            HOST_TO_AGENT,
            {**body, "sid": self._sid, "seq": self._seq, "echo": self._echo},
            max_frame=MAX_FRAME,
        )
        if len(self._out) + len(frame) > self.max_out or len(self._unacked) >= _MAX_UNACKED:
            self._drop(t, f"link down: the agent at {self._where} is not reading")
            return
        self._out += frame
        self._unacked[self._seq] = t
        self._t_sent = t
        self._flush(t)

    def _flush(self, t: float) -> None:
        try:
            while self._out and self._sock is not None:
                n = self._sock.send(self._out)
                del self._out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            self._drop(t, f"link down: {self._where} ({exc})")

    def _drop(self, t: float, why: str, *, retry: bool = True) -> None:
        if self._sock is not None:
            self._sock.close()
        if why != self._why and retry:
            log.warning("myRIO %s; retrying in %.1f s", why, self._backoff)
        self.errors += 1
        self._sock, self._state, self._why = None, "down", why
        self._out.clear()
        self._unacked.clear()
        self._splitter = FrameSplitter(self.key, AGENT_TO_HOST)
        self._applied = None
        self._retry_at = t + self._backoff if retry else float("inf")
        self._backoff = min(2.0, self._backoff * 2)
