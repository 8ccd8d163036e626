"""The actuator as a real process: the ``actuator`` pipe, the e-stop (SIGUSR1, the flag) and a
cut link to the valves (the sim backend's link-cut flag)."""

import os
import signal
import time

from fusion_svc.estop import clear_flag, flag_path, read_flag
from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.sim.backend import link_cut_path
from fusion_svc.sim.world import WorldReader, world_path
from fusion_svc.wire import ActuatorFrame, CommandFrame


class _Central:
    """Sends a command every 48 ms while waiting, and keeps the actuator's frames."""

    def __init__(self, fifo_dir, u=100.0):
        self.frames_in = FifoReader(fifo_dir / "actuator")
        self.w = FifoWriter(fifo_dir / "command", tap=False)
        self.u = u
        self.got: list[ActuatorFrame] = []
        self._next = 0.0

    def pump(self):
        now = time.monotonic()
        if now >= self._next:
            t = time.monotonic()
            self.w.send(
                CommandFrame(
                    "central", self.w.next_seq, t, t - 0.03, self.u, "track", False, 700.0, 700.0
                )
            )
            self._next = now + 0.048
        self.got += [f for f in self.frames_in.read() if isinstance(f, ActuatorFrame)]

    def until(self, pred, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump()
            if pred():
                return True
            time.sleep(0.002)
        return False

    def close(self):
        self.frames_in.close()
        self.w.close()


def _closed(world):
    s = world.read()
    return s is not None and s.inlet_mA == 0.0 and s.outlet_mA == 0.0


def test_sigusr1_estop_flag_clear_and_a_cut_link_on_the_real_process(fifo_dir, spawn):
    c = _Central(fifo_dir)
    try:
        proc = spawn(
            "actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "40"
        )
        world = WorldReader(world_path(fifo_dir))
        assert c.until(lambda: world.read() is not None and world.read().inlet_mA == 100.0)
        assert c.until(lambda: c.got and c.got[-1].applying and c.got[-1].inlet_mA == 100.0)
        # SIGUSR1: closed at once, the flag written by the actuator, state estop
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGUSR1)
        while not _closed(world) and time.monotonic() < t0 + 2.0:
            time.sleep(0.0005)
        dt = time.monotonic() - t0
        assert _closed(world) and dt < 0.1, f"SIGUSR1 → closed took {dt * 1000:.0f} ms"
        flag = read_flag(fifo_dir)
        assert flag is not None and flag.mode == "hold" and "SIGUSR1" in flag.by
        assert c.until(lambda: c.got[-1].state == "estop")
        assert not c.until(lambda: not _closed(world), timeout=0.5)  # commands do not reopen
        assert flag_path(fifo_dir).exists()  # the actuator never clears it
        # cleared by a person: commands are applied again
        assert clear_flag(fifo_dir)
        assert c.until(lambda: world.read().inlet_mA == 100.0)
        assert c.until(lambda: c.got[-1].state == "track" and c.got[-1].applying)
        # a cut link: fault, valves closed, applied unknown; back when the link is
        link_cut_path(fifo_dir).touch()
        assert c.until(lambda: c.got[-1].state == "fault" and _closed(world))
        assert c.got[-1].inlet_mA is None and "link cut" in c.got[-1].reason
        link_cut_path(fifo_dir).unlink()
        assert c.until(lambda: c.got[-1].state == "track" and world.read().inlet_mA == 100.0)
        proc.terminate()
        assert proc.wait(timeout=10) == 0
    finally:
        c.close()
