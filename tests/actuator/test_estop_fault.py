"""The actuator's e-stop and backend-fault handling on a simulated clock, and what it tells
central on the ``actuator`` pipe. (E-stop on a real process: test_estop_process.py.)"""

import argparse
import json
import logging
import types

import pytest

from fusion_svc.actuator import loop
from fusion_svc.actuator.valves import CLOSED, ValveCurrents
from fusion_svc.config import config_from_dict
from fusion_svc.estop import clear_flag, flag_path, write_flag
from tests.actuator.clock_world import World, cmd


def _run(monkeypatch, tmp_path, arrivals, events=(), *, duration=2.0, actuator=None):
    world = World(arrivals, events)
    monkeypatch.setattr(loop, "time", types.SimpleNamespace(monotonic=world.monotonic))
    monkeypatch.setattr(loop, "select", types.SimpleNamespace(select=world.select))
    monkeypatch.setattr(loop, "FifoReader", world.reader)
    monkeypatch.setattr(loop, "FifoWriter", world.writer)
    monkeypatch.setattr(loop, "make_backend", world.backend)
    monkeypatch.setattr(loop, "Lifecycle", lambda: types.SimpleNamespace(should_stop=bool))
    cfg = config_from_dict({"actuator": (actuator or {}) | {"max_slew_mA_s": 0}})
    monkeypatch.setattr(loop, "load_config", lambda path: cfg)
    args = argparse.Namespace(
        config=None, fifo_dir=str(tmp_path), backend=None, duration=duration, model=None
    )
    assert loop.run(args) == 0
    return world


def _stream(t0, t1, u=150.0):
    """A command every 48 ms from t0 to t1."""
    n = int((t1 - t0) / 0.048) + 1
    return [(t0 + 0.048 * k, cmd(t0 + 0.048 * k, u=u, seq=k)) for k in range(n)]


def _status(tmp_path):
    return json.loads((tmp_path / "status" / "actuator.json").read_text())


@pytest.mark.parametrize("mode", ["hold", "vent"])
def test_the_estop_flag_closes_the_valves_at_once_and_holds_until_cleared(
    monkeypatch, tmp_path, mode
):
    events = [
        (100.5, lambda w: write_flag(tmp_path, mode, by="test")),
        (101.0, lambda w: clear_flag(tmp_path)),
    ]
    world = _run(monkeypatch, tmp_path, _stream(100.05, 1.5 + 100.0), events, duration=1.6)
    safe = CLOSED if mode == "hold" else ValveCurrents(0.0, 190.0)
    during = [v for t, v in world.sets if 100.5 <= t < 101.0]
    assert during and all(v == safe for v in during)  # commands are not applied meanwhile
    first = min(t for t, v in world.sets if t >= 100.5)
    assert first == pytest.approx(100.5)  # at the flag's appearance, not at the next command
    assert world.frames[-1].state == "hold" and world.frames[-1].reason == "actuator stopping"
    after = [v for t, v in world.sets if 101.0 < t < 101.5]
    assert after and after[-1] == ValveCurrents(150.0, 0.0)  # cleared: applied again
    est = [f for f in world.frames if f.state == "estop"]
    assert est and all("estop --clear" in f.reason and not f.applying for f in est)
    assert [f for f in world.frames if 100.05 < f.t_send < 100.5][-1].applying
    assert not flag_path(tmp_path).exists()
    st = _status(tmp_path)
    assert st["estops"] == 1 and st["commands_held"] >= 9


def test_a_backend_fault_goes_to_safe_state_fault_retries_with_backoff_logs_once(
    monkeypatch, tmp_path, caplog
):
    def cut(w):
        w.fault = "link lost"

    def mend(w):
        w.fault = None

    events = [(100.5, cut), (103.0, mend)]
    with caplog.at_level(logging.WARNING):
        world = _run(monkeypatch, tmp_path, _stream(100.05, 103.5), events, duration=3.6)
    faulted = [f for f in world.frames if f.state == "fault"]
    assert faulted and all(f.inlet_mA is None and not f.applying for f in faulted)
    assert faulted[0].reason == "link lost"
    # to safe at once, then retried at growing intervals (not on every command)
    tries = [t for t, v in world.sets if 100.5 <= t < 103.0]
    assert all(v == CLOSED for t, v in world.sets if 100.5 <= t < 103.0)
    gaps = [b - a for a, b in zip(tries, tries[1:], strict=False)]
    assert len(tries) <= 8 and gaps == sorted(gaps) and gaps[-1] > 0.5, tries
    assert len([m for m in caplog.messages if "valve backend fault" in m]) == 1
    assert len([m for m in caplog.messages if "recovered" in m]) == 1
    # recovered: the next commands are applied, and say so
    assert world.sets[-2][1] == ValveCurrents(150.0, 0.0)
    assert [f for f in world.frames if f.t_send > 103.1][0].applying
    st = _status(tmp_path)
    assert st["fault_episodes"] == 1 and st["fault_retries"] >= 3


def test_a_backend_that_raises_is_a_fault_not_a_crash(monkeypatch, tmp_path):
    def fail(w):
        w.raises = True

    world = _run(monkeypatch, tmp_path, _stream(100.05, 100.9), [(100.5, fail)], duration=1.0)
    assert world.frames[-2].state == "fault"
    assert "OSError: link down" in world.frames[-2].reason


def test_applied_is_what_the_backend_acknowledged_not_what_was_commanded(monkeypatch, tmp_path):
    # a backend that takes the currents but cannot acknowledge them (applied unknown, no
    # fault word): the frames and the status file say unknown, never the commanded current
    def unack(w):
        w.unacked = True

    world = _run(monkeypatch, tmp_path, _stream(100.05, 100.9), [(100.5, unack)], duration=1.0)
    early = [f for f in world.frames if f.t_send < 100.5]
    assert early[-1].inlet_mA == 150.0 and early[-1].cmd_inlet_mA == 150.0
    late = [f for f in world.frames if 100.55 < f.t_send < 100.95]
    assert late and all(f.inlet_mA is None and f.cmd_inlet_mA is not None for f in late)
    assert all(not f.applying for f in late)


def test_sigusr1_alone_writes_the_flag_and_a_later_vent_switches_the_mode(monkeypatch, tmp_path):
    import os
    import signal

    from fusion_svc.estop import read_flag

    def usr1(w):
        os.kill(os.getpid(), signal.SIGUSR1)

    def vent(w):
        write_flag(tmp_path, "vent", by="test")
        usr1(w)

    events = [(100.5, usr1), (100.8, vent)]
    before = signal.getsignal(signal.SIGUSR1)
    world = _run(monkeypatch, tmp_path, _stream(100.05, 101.2), events, duration=1.2)
    assert all(v == CLOSED for t, v in world.sets if 100.5 <= t < 100.8)
    assert all(v == ValveCurrents(0.0, 190.0) for t, v in world.sets if 100.8 <= t < 101.2)
    assert [t for t, v in world.sets if t >= 100.5][0] == pytest.approx(100.5)
    flag = read_flag(tmp_path)
    assert flag.mode == "vent" and _status(tmp_path)["estops"] == 1
    assert signal.getsignal(signal.SIGUSR1) is before  # the handler was put back
