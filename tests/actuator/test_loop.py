"""The actuator as a real process on real pipes."""

import json
import time

from fusion_svc.pipes import FifoWriter
from fusion_svc.sim.world import WorldReader, world_path
from fusion_svc.wire import CommandFrame


def _cmd(w, u, mode="track"):
    t = time.monotonic()
    return CommandFrame(src="central", seq=w.next_seq, t_send=t, t_capture=t - 0.03, u_mA=u,
                        mode=mode, beam_hold=False, ref_mm=700.0, est_mm=700.0)


def _wait(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.01)
    return None


def test_applies_commands_watchdog_closes_valves(fifo_dir, spawn):
    proc = spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "20")
    world = WorldReader(world_path(fifo_dir))
    assert _wait(world.read), "actuator never published the sim world"
    w = FifoWriter(fifo_dir / "command")
    assert _wait(lambda: w.send(_cmd(w, 150.0))), "actuator never opened the command pipe"
    for _ in range(10):
        w.send(_cmd(w, 150.0))
        time.sleep(0.05)
    s = world.read()
    assert s.inlet_mA == 150.0 and s.outlet_mA == 0.0
    # out-of-limit command is clamped, negative goes to the outlet
    w.send(_cmd(w, -999.0))
    assert _wait(lambda: world.read().outlet_mA == 190.0)
    # silence: the watchdog closes both valves within 250 ms (+ one loop period)
    t_last = time.monotonic()
    closed = _wait(lambda: (lambda s: s.inlet_mA == 0.0 and s.outlet_mA == 0.0)(world.read()),
                   timeout=2.0)
    assert closed and time.monotonic() - t_last < 0.25 + 0.2
    proc.terminate()
    assert proc.wait(timeout=10) == 0
    st = json.loads((fifo_dir / "status" / "actuator.json").read_text())
    assert st["state"] == "stopped" and st["commands_applied"] >= 11
    assert st["latency_ms"]["n"] >= 11 and st["watchdog_trips"] >= 1


def test_garbage_on_command_pipe_is_counted_not_fatal(fifo_dir, spawn):
    import os
    proc = spawn("actuator", "--fifo-dir", str(fifo_dir), "--duration", "20")
    w = FifoWriter(fifo_dir / "command")
    assert _wait(lambda: w.send(_cmd(w, 120.0)))
    fd = os.open(fifo_dir / "command", os.O_WRONLY | os.O_NONBLOCK)
    os.write(fd, b"\x85garbage\xc1 and more" * 3)
    os.close(fd)
    time.sleep(0.1)
    w.send(_cmd(w, 130.0))
    world = WorldReader(world_path(fifo_dir))
    assert _wait(lambda: world.read().inlet_mA == 130.0)
    assert proc.poll() is None
    st = _wait(lambda: (lambda d: d if d["garbage_bytes"] > 0 else None)(
        json.loads((fifo_dir / "status" / "actuator.json").read_text())), timeout=3)
    assert st is not None
