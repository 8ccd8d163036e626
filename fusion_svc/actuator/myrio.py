"""The real valve backend: an NI myRIO driving C/AO0 (inlet driver) and C/AO1 (outlet driver).

Two ways, one wire protocol:

- a small agent on the myRIO (:mod:`fusion_svc.actuator.myrio_agent`, Python + ``nifpga``)
  reached over TCP: this client sends one JSON line per command,
  ``{"seq": n, "ao0_mA": inlet, "ao1_mA": outlet}``, and the agent answers
  ``{"seq": n, "ok": true}`` (or ``"ok": false, "error": ...``). The agent closes both valves
  when its link goes quiet (its own watchdog), so a dead host never leaves a valve open.
- ``nifpga`` from the host: :class:`NiFpgaOutputs` is the same output stage in-process.

STATUS: written against the nifpga API and tested over loopback with a stand-in FPGA session;
it has not been run on a myRIO yet.
"""

from __future__ import annotations

import json
import logging
import socket
import time

from ..errors import ConfigError, DeviceError
from .valves import CLOSED, ValveCurrents

__all__ = ["MyRioClient", "NiFpgaOutputs", "ma_to_volts"]

log = logging.getLogger(__name__)


def ma_to_volts(current_mA: float, *, volts_per_mA: float, max_volts: float) -> float:
    """Voltage on a myRIO AO pin for a valve-driver current (driver input scale), clamped."""
    return max(0.0, min(current_mA * volts_per_mA, max_volts))


class NiFpgaOutputs:
    """Writes the two AO channels through an open ``nifpga`` session.

    Parameters
    ----------
    session : an object with ``registers[name].write(value)`` (``nifpga.Session``)
    ao0, ao1 : register names of C/AO0 and C/AO1 in the FPGA personality
    volts_per_mA, max_volts : the valve drivers' input scale
    """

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

    def write(self, c: ValveCurrents) -> None:
        regs = self.session.registers  # type: ignore[attr-defined]
        regs[self.ao0].write(
            ma_to_volts(c.inlet_mA, volts_per_mA=self.volts_per_mA, max_volts=self.max_volts)
        )
        regs[self.ao1].write(
            ma_to_volts(c.outlet_mA, volts_per_mA=self.volts_per_mA, max_volts=self.max_volts)
        )


class MyRioClient:
    """Actuator backend speaking to the myRIO agent over TCP. Never blocks longer than
    ``timeout_s`` per command; a lost link is retried with backoff and reported."""

    name = "myrio"

    def __init__(self, host: str, port: int, *, timeout_s: float = 0.05) -> None:
        if not host:
            raise ConfigError("actuator.myrio_host: expected the myRIO agent's address, found ''")
        self.addr = (host, port)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._rx = b""
        self._seq = 0
        self._retry_at = 0.0
        self.errors = 0
        self.currents = CLOSED
        self._connect(time.monotonic(), first=True)

    def _connect(self, now: float, *, first: bool = False) -> bool:
        try:
            self._sock = socket.create_connection(self.addr, timeout=self.timeout_s)
            self._sock.settimeout(self.timeout_s)
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return True
        except OSError as exc:
            self._sock = None
            self._retry_at = now + 1.0
            if first:
                raise DeviceError(
                    f"myRIO agent at {self.addr[0]}:{self.addr[1]}: cannot connect ({exc})"
                ) from None
            return False

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        self.currents = currents
        if self._sock is None and (t < self._retry_at or not self._connect(t)):
            return
        self._seq += 1
        msg = {"seq": self._seq, "ao0_mA": currents.inlet_mA, "ao1_mA": currents.outlet_mA}
        sock = self._sock
        if sock is None:
            return
        try:
            sock.sendall((json.dumps(msg) + "\n").encode())
            while b"\n" not in self._rx:
                chunk = sock.recv(4096)
                if not chunk:
                    raise ConnectionError("agent closed the link")
                self._rx += chunk
            line, self._rx = self._rx.split(b"\n", 1)
            reply = json.loads(line)
            if not reply.get("ok"):
                self.errors += 1
                log.warning("myRIO agent refused command %d: %s", self._seq, reply.get("error"))
        except (OSError, ValueError, ConnectionError) as exc:
            self.errors += 1
            log.warning("myRIO link lost (%s); retrying in 1 s", exc)
            self._drop(t)

    def _drop(self, t: float) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._rx = b""
        self._retry_at = t + 1.0

    def start(self, t: float) -> None:
        """Nothing to do: the real bladder needs no starting."""

    def tick(self, t: float) -> int:
        return 0

    @property
    def next_tick(self) -> float:
        return time.monotonic() + 0.1

    def close(self) -> None:
        self.set_valves(CLOSED, time.monotonic())
        self._drop(time.monotonic())
