"""A simulated clock and I/O for the actuator's loop (``fusion_svc.actuator.loop``), shared by
the tests that run it without processes: test_safety.py, test_estop_fault.py."""

from __future__ import annotations

import types

from fusion_svc.actuator.valves import CLOSED, ValveCurrents
from fusion_svc.wire import ActuatorFrame, CommandFrame


def cmd(t_send, u=150.0, seq=1, src="central", mode="track"):
    """A command frame sent at ``t_send`` (captured 30 ms before), ``u`` mA."""
    return CommandFrame(src, seq, t_send, t_send - 0.03, u, mode, False, 700.0, 700.0)


class World:
    """A clock that moves only in select() (to the timeout or the next event), command
    arrivals, events run at given times (write a flag, cut the link), a backend that records
    what it is told and can be made to fail, and the frames sent on the ``actuator`` pipe."""

    def __init__(self, arrivals, events=(), t0=100.0, period=0.048):
        self.t = t0
        self.arrivals = sorted(arrivals, key=lambda a: a[0])
        self.events = sorted(events, key=lambda e: e[0])
        self.period = period
        self.sets: list[tuple[float, ValveCurrents]] = []
        self.frames: list[ActuatorFrame] = []
        self.fault: str | None = None  # the backend's fault while set
        self.raises = False  # set_valves raises while set
        self.unacked = False  # the backend takes currents but cannot acknowledge them

    def monotonic(self):
        return self.t

    def select(self, r, w, x, timeout):
        nxt = [a for a, _ in self.arrivals if a > self.t] + [e for e, _ in self.events]
        self.t = min([self.t + timeout, *nxt])
        while self.events and self.events[0][0] <= self.t:
            self.events.pop(0)[1](self)
        return [], [], []

    def reader(self, path, *, group=None):
        world = self

        class Reader:
            decoder = types.SimpleNamespace(rejected=0, garbage_bytes=0)
            seq_gaps = 0

            def fileno(self):
                return 0

            def read(self):
                due = [f for a, f in world.arrivals if a <= world.t]
                world.arrivals = [(a, f) for a, f in world.arrivals if a > world.t]
                return due

            def close(self):
                pass

        return Reader()

    def writer(self, path, *, group=None):
        world = self

        class Writer:
            next_seq = sent = dropped = 0

            def send(self, frame):
                world.frames.append(frame)
                self.next_seq += 1
                return True

            def close(self):
                pass

        return Writer()

    def backend(self, name, cfg, fifo, *, t0):
        world = self

        class Backend:
            def __init__(self):
                self.name = "fake"
                self.next_tick = t0 + world.period
                self.valves = CLOSED

            def tick(self, now):
                while self.next_tick <= now:
                    self.next_tick += world.period

            def start(self, now):
                pass

            def set_valves(self, valves, now):
                if world.raises:
                    raise OSError("link down")
                world.sets.append((now, valves))
                self.valves = valves

            @property
            def applied(self):
                return None if world.fault or world.unacked else self.valves

            @property
            def fault(self):
                return world.fault

            def close(self):
                self.valves = CLOSED

        return Backend()
