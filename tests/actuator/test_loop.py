"""The actuator as a real process on real pipes."""

import json
import time

from fusion_svc.pipes import FifoWriter
from fusion_svc.sim.world import WorldReader, world_path
from fusion_svc.wire import CommandFrame


def _cmd(w, u, mode="track"):
    t = time.monotonic()
    return CommandFrame(
        src="central",
        seq=w.next_seq,
        t_send=t,
        t_capture=t - 0.03,
        u_mA=u,
        mode=mode,
        beam_hold=False,
        ref_mm=700.0,
        est_mm=700.0,
    )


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
    # out-of-limit command is clamped, negative goes to the outlet (slew-limited: ~95 ms)
    last = _cmd(w, -999.0)
    w.send(last)
    assert _wait(lambda: world.read().outlet_mA == 190.0, timeout=0.2)
    # silence: the watchdog closes both valves on its deadline, 250 ms after the last command
    # (the sim world's own time stamp of the closing state, polled every 1 ms so that the
    # first closed state is seen before the plant's next step overwrites it)
    end = time.monotonic() + 2.0
    while (s := world.read()).outlet_mA != 0.0 and time.monotonic() < end:
        time.sleep(0.001)
    assert s.inlet_mA == 0.0 and s.outlet_mA == 0.0
    # never before the deadline; after it by at most one period (the deadline test below
    # measures the spread: median < 15 ms); provisional under load
    assert 0.25 <= s.t - last.t_send < 0.25 + 0.048, s.t - last.t_send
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
    st = _wait(
        lambda: (lambda d: d if d["garbage_bytes"] > 0 else None)(
            json.loads((fifo_dir / "status" / "actuator.json").read_text())
        ),
        timeout=3,
    )
    assert st is not None


class _Clock:
    """Monotonic time that moves only when the loop waits in select()."""

    def __init__(self, t0=100.0):
        self.t = t0
        self.wakeups = 0

    def monotonic(self):
        return self.t

    def select(self, r, w, x, timeout):
        self.t += timeout
        self.wakeups += 1
        return [], [], []


class _Backend:
    name = "fake"

    def __init__(self, t0):
        self.next_tick = t0 + 0.25

    def tick(self, now):
        while self.next_tick <= now:
            self.next_tick += 0.25

    def start(self, now):
        pass

    def set_valves(self, valves, now):
        self.applied = valves

    applied = None
    fault = None

    def close(self):
        pass


def test_status_fields_are_built_only_when_the_file_is_due(tmp_path, monkeypatch):
    # the percentiles over up to 50,000 latencies are for the status file, once a second; the
    # loop wakes up at every backend tick (here every 0.25 s) and must not build them there
    import argparse
    import types

    from fusion_svc.actuator import loop
    from fusion_svc.status import StatusWriter

    clock = _Clock()
    writes = []

    class Status(StatusWriter):
        def update(self, now, *, force=False, **fields):
            wrote = super().update(now, force=force, **fields)
            writes.extend([now] if wrote else [])
            return wrote

    built = []
    percentile = loop._percentile_ms
    monkeypatch.setattr(loop, "_percentile_ms", lambda v, q: built.append(q) or percentile(v, q))
    monkeypatch.setattr(loop, "time", types.SimpleNamespace(monotonic=clock.monotonic))
    monkeypatch.setattr(loop, "select", types.SimpleNamespace(select=clock.select))
    monkeypatch.setattr(loop, "make_backend", lambda name, cfg, fifo, *, t0: _Backend(t0))
    monkeypatch.setattr(loop, "Lifecycle", lambda: types.SimpleNamespace(should_stop=bool))
    monkeypatch.setattr(loop, "StatusWriter", Status)
    args = argparse.Namespace(
        config=None, fifo_dir=str(tmp_path), backend=None, duration=3.0, model=None
    )
    assert loop.run(args) == 0
    assert writes == [100.0, 101.0, 102.0, 103.0, 103.0]  # 1 Hz, then the final forced one
    # at 100.0 (timeout 0), then at each backend tick (every 0.25 s) and each heartbeat frame
    # (every HEARTBEAT_S) to 103.0: many wake-ups, but the fields are built only for a file
    assert 13 < clock.wakeups <= 13 + 3.0 / loop.HEARTBEAT_S + 1
    assert len(built) == 2 * len(writes)  # p50 and p99, for each file written only
    st = json.loads((tmp_path / "status" / "actuator.json").read_text())
    assert st["state"] == "stopped" and st["latency_ms"] == {"p50": None, "p99": None, "n": 0}


def _status(fifo_dir):
    try:
        return json.loads((fifo_dir / "status" / "actuator.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def test_an_old_command_left_in_the_pipe_is_not_applied_by_a_restarted_actuator(fifo_dir, spawn):
    import os

    # the pipe outlives its reader (systemd's ListenFIFO= holds it open): a command written
    # 30 s before the actuator starts waits in it
    path = fifo_dir / "command"
    os.mkfifo(path, 0o600)
    holder = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    try:
        w = FifoWriter(path)
        old = _cmd(w, 150.0)
        assert w.send(
            CommandFrame(**{**_fields(old), "t_send": old.t_send - 30.0, "t_capture": 0.0})
        )
        w.close()
        spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "20")
        st = _wait(lambda: (lambda d: d if d and d["commands_stale"] else None)(_status(fifo_dir)))
    finally:
        os.close(holder)
    assert st is not None, "the old command was never refused"
    world = WorldReader(world_path(fifo_dir))
    s = world.read()
    assert s.inlet_mA == 0.0 and s.outlet_mA == 0.0
    assert st["commands_applied"] == 0 and st["commands_stale"] == 1
    w = FifoWriter(path)  # a fresh one is applied
    assert _wait(lambda: w.send(_cmd(w, 120.0)))
    assert _wait(lambda: world.read().inlet_mA == 120.0)


def _fields(f):
    import dataclasses

    return {k.name: getattr(f, k.name) for k in dataclasses.fields(f) if k.init}


def test_a_future_dated_huge_seq_command_does_not_block_the_next_genuine_one(fifo_dir, spawn):
    spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "20")
    world = WorldReader(world_path(fifo_dir))
    assert _wait(world.read)
    w = FifoWriter(fifo_dir / "command")
    assert _wait(lambda: w.send(_cmd(w, 100.0)))
    assert _wait(lambda: world.read().inlet_mA == 100.0)
    bad = CommandFrame(**{**_fields(_cmd(w, 190.0)), "t_send": 1e11, "seq": 2**62})
    assert w.send(bad)
    time.sleep(0.05)
    assert world.read().inlet_mA == 100.0  # refused: not applied
    w2 = FifoWriter(fifo_dir / "command")  # and a restarted central, seq from 0 again
    for u in (110.0, 120.0):
        w2.send(_cmd(w2, u))
        assert _wait(lambda u=u: world.read().inlet_mA == u, timeout=2.0), f"{u} not applied"
    st = _wait(lambda: (lambda d: d if d and d["commands_future"] else None)(_status(fifo_dir)))
    assert st is not None and st["commands_future"] == 1


def test_watchdog_closes_the_valves_on_its_deadline_measured_on_the_process(fifo_dir, spawn):
    """Several silences after a stream of commands: each time the sim world shows both valves
    closed within watchdog_s + one period (0.048 s) of the last command's t_send, and the
    median within 15 ms of the deadline (the loop waits for the deadline itself, not for the
    next plant tick, which would make it up to a period late)."""
    spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "30")
    world = WorldReader(world_path(fifo_dir))
    assert _wait(world.read)
    w = FifoWriter(fifo_dir / "command")
    assert _wait(lambda: w.send(_cmd(w, 100.0)))
    late = []
    for k in range(8):
        for _ in range(4):
            last = _cmd(w, 100.0 + k)
            assert w.send(last)
            time.sleep(0.048 + 0.007 * k)  # a different phase against the plant's ticks
        end = time.monotonic() + 2.0
        s = None  # (a read that returns None — seen once in a loaded CI run — polls again)
        while (s is None or s.inlet_mA != 0.0) and time.monotonic() < end:
            s = world.read()
            time.sleep(0.001)  # the first state that shows them closed is the one closing them
        closed = s if s is not None and s.inlet_mA == 0.0 and s.t > last.t_send else None
        assert closed is not None
        late.append(closed.t - last.t_send - 0.25)
    late.sort()
    print(f"watchdog close after the deadline, ms: {[round(x * 1000, 1) for x in late]}")
    assert late[-1] < 0.048, late
    assert late[len(late) // 2] < 0.015, late


def test_the_actuator_reports_at_least_every_heartbeat_with_no_command(fifo_dir, spawn):
    """With no central (no command), the actuator still sends its frame every HEARTBEAT_S: a
    central that restarts learns what the valves apply before its first command."""
    from fusion_svc.actuator.loop import HEARTBEAT_S
    from fusion_svc.pipes import FifoReader
    from fusion_svc.wire import ActuatorFrame

    reader = FifoReader(fifo_dir / "actuator")
    try:
        spawn("actuator", "--backend", "sim", "--fifo-dir", str(fifo_dir), "--duration", "20")
        got: list[tuple[float, ActuatorFrame]] = []
        assert _wait(lambda: got.extend((time.monotonic(), f) for f in reader.read()) or got)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            time.sleep(0.01)
            got += [(time.monotonic(), f) for f in reader.read()]
    finally:
        reader.close()
    frames = [f for _, f in got if isinstance(f, ActuatorFrame)]
    assert len(frames) >= 1.5 / HEARTBEAT_S * 0.8, len(frames)
    gaps = [b.t_send - a.t_send for a, b in zip(frames, frames[1:], strict=False)]
    # by the frames' own stamps; generous for a loaded machine, but a frame only on changes
    # (the state stays `hold`) would give one or two frames in all
    assert max(gaps) < 3 * HEARTBEAT_S, max(gaps)
    assert {f.state for f in frames} == {"hold"} and frames[-1].inlet_mA == 0.0
