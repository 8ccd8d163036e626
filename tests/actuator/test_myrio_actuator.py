"""The actuator process on the myRIO backend, end to end over loopback: commands through the
command pipe reach the agent's outputs (authenticated), the actuator's frames report what the
agent acknowledged as applied, and a lost agent is a `fault` (valves to safe, applied unknown)
that recovers when the agent is back (issue 14, findings 1 and 2)."""

from __future__ import annotations

import time

from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.wire import ActuatorFrame, CommandFrame


def _cmd(w, u):
    t = time.monotonic()
    return CommandFrame("central", w.next_seq, t, t - 0.02, u, "track", False, 700.0, 700.0)


def test_the_actuator_drives_the_agent_and_reports_its_acknowledged_current(
    fifo_dir, tmp_path, spawn, run_agent, key_file
):
    agent = run_agent(watchdog_s=0.2)
    cfg = tmp_path / "myrio.toml"
    cfg.write_text(
        f'[actuator]\nbackend = "myrio"\nmyrio_host = "127.0.0.1"\nmyrio_port = {agent.port}\n'
        f'myrio_key_file = "{key_file}"\nmax_slew_mA_s = 0\n'
    )
    frames = FifoReader(fifo_dir / "actuator")
    cmd = FifoWriter(fifo_dir / "command", tap=False)
    got: list[ActuatorFrame] = []

    def pump(seconds, until=lambda: False, u=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            if u is not None:
                cmd.send(_cmd(cmd, u))
            got.extend(f for f in frames.read() if isinstance(f, ActuatorFrame))
            time.sleep(0.03)
        return until()

    try:
        spawn("actuator", "--fifo-dir", str(fifo_dir), "--config", str(cfg), "--duration", "30")
        applying = pump(
            10.0,
            lambda: bool(got) and got[-1].state == "track" and got[-1].inlet_mA == 120.0,
            120.0,
        )
        assert applying, got[-1:] or "no actuator frame"
        assert agent.last()[1:] == (120.0, 0.0)  # the agent's output: ao0 (inlet), ao1
        # the agent goes away: the actuator says fault, applied unknown, and commands are held
        agent.stop()
        n = len(got)
        faulted = pump(5.0, lambda: any(f.state == "fault" for f in got[n:]), 120.0)
        assert faulted, [(f.state, f.reason) for f in got[n:]][-3:]
        fault = next(f for f in got[n:] if f.state == "fault")
        assert fault.inlet_mA is None and fault.reason
        # a new agent on the same port: the client reconnects (backoff) and applies again
        agent2 = run_agent(port=agent.port, watchdog_s=0.2)
        back = pump(10.0, lambda: got[-1].state == "track" and got[-1].inlet_mA == 90.0, 90.0)
        assert back, got[-1]
        assert agent2.last()[1:] == (90.0, 0.0)
    finally:
        frames.close()
        cmd.close()
