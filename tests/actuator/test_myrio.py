import socket
import threading

import pytest

from fusion_svc.actuator.myrio import MyRioClient, NiFpgaOutputs, ma_to_volts
from fusion_svc.actuator.myrio_agent import serve
from fusion_svc.actuator.valves import ValveCurrents
from fusion_svc.errors import ConfigError, DeviceError


class _Reg:
    def __init__(self, log, name):
        self.log, self.name = log, name

    def write(self, v):
        self.log.append((self.name, v))


class FakeSession:
    """Stand-in for nifpga.Session at the binding boundary."""

    def __init__(self):
        self.log = []
        self.registers = {n: _Reg(self.log, n) for n in ("C.AO0", "C.AO1")}


@pytest.fixture
def agent():
    session = FakeSession()
    srv = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()
    th = threading.Thread(
        target=serve,
        args=(NiFpgaOutputs(session), srv),
        kwargs={"watchdog_s": 0.2, "should_stop": stop.is_set},
        daemon=True,
    )
    th.start()
    yield session, srv.getsockname()[1]
    stop.set()
    th.join(timeout=2)
    srv.close()


def test_client_drives_both_outputs_through_the_agent(agent):
    session, port = agent
    c = MyRioClient("127.0.0.1", port, timeout_s=1.0)
    c.set_valves(ValveCurrents(100.0, 0.0), 0.0)
    assert c.errors == 0
    assert (
        "C.AO0",
        pytest.approx(ma_to_volts(100.0, volts_per_mA=5 / 200, max_volts=5)),
    ) in session.log
    c.close()
    assert session.log[-2:] == [("C.AO0", 0.0), ("C.AO1", 0.0)]


def test_agent_refuses_bad_command_and_closes_valves(agent):
    session, port = agent
    s = socket.create_connection(("127.0.0.1", port), timeout=1)
    s.sendall(b'{"seq": 1, "ao0_mA": 50, "ao1_mA": 50}\n')
    reply = s.recv(4096)
    assert b'"ok": false' in reply and b"both open" in reply
    assert session.log[-2:] == [("C.AO0", 0.0), ("C.AO1", 0.0)]
    s.close()


def test_missing_host_and_unreachable_agent():
    with pytest.raises(ConfigError, match="myrio_host"):
        MyRioClient("", 5005)
    port = socket.create_server(("127.0.0.1", 0))
    p = port.getsockname()[1]
    port.close()
    with pytest.raises(DeviceError, match="cannot connect"):
        MyRioClient("127.0.0.1", p)


def test_agent_survives_a_reset_client_and_takes_the_next(agent):
    import struct

    session, port = agent
    s = socket.create_connection(("127.0.0.1", port), timeout=1)
    s.sendall(b'{"seq": 1, "ao0_mA": 80, "ao1_mA": 0}\n')
    s.recv(4096)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    s.close()  # RST, not FIN
    c = MyRioClient("127.0.0.1", port, timeout_s=1.0)
    c.set_valves(ValveCurrents(120.0, 0.0), 0.0)
    assert c.errors == 0
    assert session.log[-2][0] == "C.AO0" and session.log[-2][1] > 0
    c.close()
