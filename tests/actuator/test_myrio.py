"""The host side of the myRIO link (:class:`MyRioClient`) against the real agent over loopback,
and :class:`NiFpgaOutputs` against a stand-in ``nifpga`` session."""

from __future__ import annotations

import socket
import time

import pytest

from fusion_svc.actuator.myrio import MyRioClient, NiFpgaOutputs, ma_to_volts
from fusion_svc.actuator.myrio_wire import AGENT_TO_HOST, AgentLimits, seal, write_new_key
from fusion_svc.actuator.valves import CLOSED, ValveCurrents
from fusion_svc.errors import ConfigError


class _Reg:
    def __init__(self, log, name, fail):
        self.log, self.name, self.fail = log, name, fail

    def write(self, v):
        if self.fail:
            raise RuntimeError("FPGA session lost")
        self.log.append((self.name, v))


class FakeSession:
    """Stand-in for nifpga.Session at the binding boundary."""

    def __init__(self, *, fail=False):
        self.log = []
        self.registers = {n: _Reg(self.log, n, fail) for n in ("C.AO0", "C.AO1")}


def pump(c: MyRioClient, cond, timeout: float = 2.0) -> bool:
    """Tick the client (as the actuator loop does) until ``cond()`` or ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        c.tick(time.monotonic())
        if cond():
            return True
        time.sleep(0.005)
    return cond()


@pytest.fixture
def client(key_file):
    made: list[MyRioClient] = []

    def _make(port: int, **kw) -> MyRioClient:
        c = MyRioClient("127.0.0.1", port, key_file=str(kw.pop("key_file", key_file)), **kw)
        made.append(c)
        return c

    yield _make
    for c in made:
        c.close()


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# ------------------------------------------------------------------ through the agent


def test_client_drives_both_outputs_through_the_agent(run_agent, client):
    a = run_agent()
    c = client(a.port)
    assert pump(c, lambda: c.fault is None)
    c.set_valves(ValveCurrents(100.0, 0.0), time.monotonic())
    assert pump(c, lambda: c.applied == ValveCurrents(100.0, 0.0))
    assert a.last()[1:] == (100.0, 0.0) and c.fault is None
    c.set_valves(ValveCurrents(0.0, 60.0), time.monotonic())
    assert pump(c, lambda: c.applied == ValveCurrents(0.0, 60.0))
    c.close()
    assert a.wait_for(lambda: a.agent.stats["releases"] == 1)
    assert a.last()[1:] == (0.0, 0.0)


def test_applied_is_what_the_agent_applied_not_what_was_commanded(run_agent, client):
    a = run_agent(limits=AgentLimits(max_slew_mA_s=200.0))
    c = client(a.port)
    assert pump(c, lambda: c.fault is None)
    c.set_valves(ValveCurrents(190.0, 0.0), time.monotonic())
    assert pump(c, lambda: c.applied is not None and c.applied.inlet_mA > 0)
    assert c.applied.inlet_mA < 190.0 and c.currents.inlet_mA == 190.0


def test_keepalives_feed_the_agents_watchdog_while_the_host_holds(run_agent, client):
    """The actuator calls set_valves only on a change; tick's keep-alives hold the link."""
    a = run_agent(watchdog_s=0.25)
    c = client(a.port)
    assert pump(c, lambda: c.fault is None)
    c.set_valves(ValveCurrents(70.0, 0.0), time.monotonic())
    pump(c, lambda: False, timeout=1.0)
    assert a.agent.stats["watchdog_trips"] == 0 and a.last()[1:] == (70.0, 0.0)
    assert c.applied == ValveCurrents(70.0, 0.0) and c.fault is None
    time.sleep(0.5)  # no ticks: the host is frozen, and the agent closes the valves
    assert a.last()[1:] == (0.0, 0.0) and a.agent.stats["watchdog_trips"] == 1


def test_a_lost_agent_is_a_fault_and_the_client_reconnects(run_agent, client):
    a = run_agent()
    port = a.port
    c = client(port)
    c.set_valves(ValveCurrents(50.0, 0.0), time.monotonic())
    assert pump(c, lambda: c.applied == ValveCurrents(50.0, 0.0))
    a.stop()
    assert pump(c, lambda: c.fault is not None and "link down" in c.fault)
    assert c.applied is None
    for _ in range(20):  # never raises while down
        c.set_valves(ValveCurrents(50.0, 0.0), time.monotonic())
    b = run_agent(port=port)
    assert pump(c, lambda: c.applied == ValveCurrents(50.0, 0.0), timeout=5.0)
    assert c.fault is None and b.last()[1:] == (50.0, 0.0)


def test_a_wrong_key_is_reported_as_auth_refused(run_agent, client, tmp_path):
    a = run_agent()
    other = tmp_path / "other.key"
    write_new_key(other)
    c = client(a.port, key_file=other)
    c.set_valves(ValveCurrents(100.0, 0.0), time.monotonic())
    assert pump(c, lambda: c.fault is not None and c.fault.startswith("auth refused"))
    assert c.applied is None
    assert all(w[1:] == (0.0, 0.0) for w in a.outputs.writes)


def test_an_agent_that_does_not_ack_is_a_fault(key, client):
    """A stand-in agent: a valid hello, then silence."""
    srv = socket.create_server(("127.0.0.1", 0))
    c = client(srv.getsockname()[1], ack_timeout_s=0.1)
    conn, _ = srv.accept()
    conn.sendall(seal(key, AGENT_TO_HOST, {"type": "hello", "v": 1, "sid": b"s" * 16, "ta": 1.0}))
    try:
        c.set_valves(ValveCurrents(80.0, 0.0), time.monotonic())
        faults = []
        assert pump(c, lambda: faults.append(c.fault) or "link down" in (c.fault or ""))
        seen = [f for f in dict.fromkeys(faults) if f]
        # first "no ack for N ms" (after 0.1 s), then the link is dropped (after 0.4 s)
        assert seen[0].startswith("no ack from the myRIO agent at") and c.applied is None
        assert "link down: no ack" in seen[-1]
        assert conn.recv(4096)  # the client did send
    finally:
        conn.close()
        srv.close()


def test_a_second_host_is_told_another_controller_is_active(run_agent, client):
    a = run_agent()
    # the second connects only once the first holds the outputs: a client's link sends its
    # command as soon as the agent's hello comes, so two made together race for the claim
    first = client(a.port)
    first.set_valves(ValveCurrents(90.0, 0.0), time.monotonic())
    assert pump(first, lambda: first.applied == ValveCurrents(90.0, 0.0))
    second = client(a.port)
    second.set_valves(ValveCurrents(10.0, 0.0), time.monotonic())
    assert pump(second, lambda: second.fault is not None and "another controller" in second.fault)
    assert second.applied is None
    assert pump(first, lambda: False, 0.3) is False and first.fault is None
    assert a.last()[1:] == (90.0, 0.0)


def test_missing_host_or_key_and_an_unreachable_agent(key_file, tmp_path):
    with pytest.raises(ConfigError, match="myrio_host"):
        MyRioClient("", 5005, key_file=str(key_file))
    with pytest.raises(ConfigError, match="myrio_key_file"):
        MyRioClient("127.0.0.1", 5005)
    loose = tmp_path / "loose.key"
    write_new_key(loose)
    loose.chmod(0o644)
    with pytest.raises(ConfigError, match=f"{loose}: expected mode 0600.*found 0644"):
        MyRioClient("127.0.0.1", 5005, key_file=str(loose))
    c = MyRioClient("127.0.0.1", _free_port(), key_file=str(key_file))  # starts; does not raise
    c.set_valves(ValveCurrents(10.0, 0.0), time.monotonic())
    assert pump(c, lambda: c.fault is not None and "cannot connect" in c.fault)
    assert c.applied is None
    c.close()


# ------------------------------------------------------------------ nifpga in-process


def test_nifpga_outputs_write_volts_and_report_what_they_applied():
    session = FakeSession()
    out = NiFpgaOutputs(session)
    assert out.applied is None and out.fault is None
    out.set_valves(ValveCurrents(100.0, 0.0), 0.0)
    assert session.log == [
        ("C.AO0", pytest.approx(ma_to_volts(100.0, volts_per_mA=5 / 200, max_volts=5))),
        ("C.AO1", 0.0),
    ]
    assert out.applied == ValveCurrents(100.0, 0.0)
    out.close()
    assert session.log[-2:] == [("C.AO0", 0.0), ("C.AO1", 0.0)] and out.applied == CLOSED


def test_nifpga_write_failure_is_a_fault_not_a_crash():
    out = NiFpgaOutputs(FakeSession(fail=True))
    out.set_valves(ValveCurrents(100.0, 0.0), 0.0)
    assert out.applied is None and "FPGA session lost" in out.fault


def test_a_lying_agent_is_a_fault_never_an_exception(key, client):
    """A stand-in agent: a valid hello, an ack of another session (ignored), one for another
    controller (not applied here), a good one, then garbage."""
    srv = socket.create_server(("127.0.0.1", 0))
    c = client(srv.getsockname()[1])
    conn, _ = srv.accept()
    sid = b"s" * 16
    conn.sendall(seal(key, AGENT_TO_HOST, {"type": "hello", "v": 1, "sid": sid, "ta": 1.0}))
    try:
        assert pump(c, lambda: c.fault is None)
        other = {
            "type": "ack",
            "sid": b"t" * 16,
            "seq": 1,
            "ok": True,
            "error": "",
            "ao0_mA": 190.0,
            "ao1_mA": 0.0,
            "ta": 2.0,
            "ctl": True,
        }
        conn.sendall(seal(key, AGENT_TO_HOST, other))
        pump(c, lambda: False, 0.05)
        assert c.applied is None and c.errors == 1  # not this session's: not believed
        conn.sendall(seal(key, AGENT_TO_HOST, other | {"sid": sid, "ctl": False}))
        pump(c, lambda: False, 0.05)
        assert c.applied is None  # this session's, but the outputs are another host's
        errors = c.errors
        conn.sendall(seal(key, AGENT_TO_HOST, other | {"sid": sid, "seq": True, "ta": 2.5}))
        pump(c, lambda: False, 0.05)
        assert c.errors == errors + 1  # a bool is no sequence number: ignored, counted
        conn.sendall(seal(key, AGENT_TO_HOST, other | {"sid": sid, "ao0_mA": True, "ta": 2.6}))
        pump(c, lambda: False, 0.05)
        assert c.applied is None  # true mA is not a current: not believed
        conn.sendall(seal(key, AGENT_TO_HOST, other | {"sid": sid, "seq": 2, "ta": 3.0}))
        assert pump(c, lambda: c.applied == ValveCurrents(190.0, 0.0))  # ours: believed
        conn.sendall(b"[" * 4000)
        assert pump(c, lambda: c.fault is not None and "bad frame" in c.fault)
        assert c.applied is None
    finally:
        conn.close()
        srv.close()
