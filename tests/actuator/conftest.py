"""Fixtures for the myRIO link: a key file, the agent on loopback in a thread with recording
outputs, and a raw peer that can send anything (good frames, lies, replays, garbage)."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from pathlib import Path

import pytest

from fusion_svc.actuator.myrio_agent_loop import Agent, AgentSettings, RecordingOutputs
from fusion_svc.actuator.myrio_wire import (
    AGENT_TO_HOST,
    HOST_TO_AGENT,
    AgentLimits,
    FrameSplitter,
    seal,
    write_new_key,
)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    p = tmp_path / "myrio.key"
    write_new_key(p)
    return p


@pytest.fixture
def key(key_file: Path) -> bytes:
    return key_file.read_bytes().strip()


class RunningAgent:
    """An :class:`Agent` serving in a thread; ``port``, ``outputs`` (recorded writes),
    ``agent`` (its stats); :meth:`stop` ends it and re-raises anything the loop raised."""

    def __init__(self, key: bytes, settings: AgentSettings, port: int = 0) -> None:
        self.outputs = RecordingOutputs()
        srv = socket.create_server(("127.0.0.1", port))
        self.port = srv.getsockname()[1]
        self.srv = srv
        self.agent = Agent(self.outputs, srv, key=key, settings=settings)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 2
        while not self.outputs.writes and time.monotonic() < deadline:
            time.sleep(0.001)

    def _run(self) -> None:
        try:
            self.agent.serve(self._stop.is_set)
        except BaseException as exc:  # noqa: BLE001 - reported by stop()
            self.error = exc

    @property
    def alive(self) -> bool:
        return self.thread.is_alive()

    def last(self) -> tuple[float, float, float]:
        return self.outputs.writes[-1]

    def wait_for(self, cond, timeout: float = 2.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.002)
        return cond()

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=3)
        self.srv.close()
        if self.error is not None:
            raise self.error


@pytest.fixture
def run_agent(key):
    """``run_agent(port=0, **settings)`` → a :class:`RunningAgent`; all are stopped at the end
    (and the test fails if a loop died on its own)."""
    agents: list[RunningAgent] = []

    def _start(port: int = 0, **kw) -> RunningAgent:
        kw.setdefault("limits", AgentLimits(max_slew_mA_s=0))  # slew tested on its own
        a = RunningAgent(key, dataclasses.replace(AgentSettings(), **kw), port)
        agents.append(a)
        return a

    yield _start
    for a in agents:
        alive = a.alive or a._stop.is_set()
        a.stop()
        assert alive, "the agent's loop ended during the test"


class RawPeer:
    """A hand-driven host: blocking socket with a timeout; reads the hello on connect."""

    def __init__(self, port: int, key: bytes, *, rcvbuf: int | None = None) -> None:
        self.key = key
        self.sock = socket.socket()
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(2.0)
        self.sock.connect(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.splitter = FrameSplitter(key, AGENT_TO_HOST)
        self.hello = self.recv()
        self.sid, self.echo, self.seq = self.hello["sid"], self.hello["ta"], 0
        self.sent: list[bytes] = []

    def frame(self, body: dict, *, key: bytes | None = None, **over) -> bytes:
        """A sealed host frame: sid, next seq and the newest echo unless overridden (a key of
        None in ``over`` removes it)."""
        self.seq += 1
        msg = {"sid": self.sid, "seq": self.seq, "echo": self.echo, **body, **over}
        msg = {k: v for k, v in msg.items() if v is not None}
        return seal(key or self.key, HOST_TO_AGENT, msg, max_frame=65535)

    def send_raw(self, data: bytes) -> None:
        self.sent.append(data)
        self.sock.sendall(data)

    def cmd(self, ao0: float, ao1: float = 0.0, **over) -> dict:
        """Send a command and return the agent's ack."""
        self.send_raw(self.frame({"type": "cmd", "ao0_mA": ao0, "ao1_mA": ao1}, **over))
        return self.recv()

    def recv(self) -> dict:
        while True:
            msg = self.splitter.next()
            if msg is not None:
                if "ta" in msg:
                    self.echo = msg["ta"]
                return msg
            data = self.sock.recv(4096)
            if not data:
                raise ConnectionError("agent closed the connection")
            self.splitter.feed(data)

    def closed_by_agent(self, timeout: float = 2.0) -> bool:
        """True once the agent has closed this connection (EOF or reset)."""
        self.sock.settimeout(timeout)
        try:
            while True:
                data = self.sock.recv(4096)
                if not data:
                    return True
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def peer(key):
    """``peer(port, **kw)`` → a connected :class:`RawPeer`; all closed at the end."""
    peers: list[RawPeer] = []

    def _connect(port: int, **kw) -> RawPeer:
        p = RawPeer(port, key, **kw)
        peers.append(p)
        return p

    yield _connect
    for p in peers:
        p.close()
