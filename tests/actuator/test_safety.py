"""The actuator's safety functions on a simulated clock: freshness, the watchdog's deadline,
the slew limit; and their configuration. (The same on a real process: test_loop.py.)"""

import argparse
import types

import pytest

from fusion_svc.actuator import loop
from fusion_svc.actuator.valves import CLOSED, ValveCurrents, slew_limit
from fusion_svc.config import config_from_dict
from fusion_svc.errors import ConfigError
from tests.actuator.clock_world import World, cmd


def _run(monkeypatch, tmp_path, arrivals, *, period=0.048, duration=2.0, actuator=None):
    world = World(arrivals, period=period)
    monkeypatch.setattr(loop, "time", types.SimpleNamespace(monotonic=world.monotonic))
    monkeypatch.setattr(loop, "select", types.SimpleNamespace(select=world.select))
    monkeypatch.setattr(loop, "FifoReader", world.reader)
    monkeypatch.setattr(loop, "make_backend", world.backend)
    monkeypatch.setattr(loop, "Lifecycle", lambda: types.SimpleNamespace(should_stop=bool))
    cfg = config_from_dict({"actuator": actuator or {}})
    monkeypatch.setattr(loop, "load_config", lambda path: cfg)
    args = argparse.Namespace(
        config=None, fifo_dir=str(tmp_path), backend=None, duration=duration, model=None
    )
    assert loop.run(args) == 0
    return world


def _status(tmp_path):
    import json

    return json.loads((tmp_path / "status" / "actuator.json").read_text())


def test_watchdog_deadline_is_waited_for_even_when_the_backend_ticks_slowly(monkeypatch, tmp_path):
    # a backend that wakes the loop once a second (the myRIO client's is 0.1 s): the valves
    # must still close 250 ms after the last command, not at the next tick
    world = _run(monkeypatch, tmp_path, [(100.1, cmd(100.1))], period=1.0, duration=3.0)
    opened = [t for t, v in world.sets if v != CLOSED]
    closed = [t for t, v in world.sets if v == CLOSED and t > 100.1]
    assert opened and opened[0] == pytest.approx(100.1)
    assert closed[0] == pytest.approx(100.1 + 0.25, abs=1e-9)
    assert _status(tmp_path)["watchdog_trips"] == 1


def test_a_command_older_than_max_age_or_ahead_of_the_clock_is_refused(monkeypatch, tmp_path):
    arrivals = [
        (100.2, cmd(100.2 - 30.0, u=150.0)),  # sat in the pipe 30 s
        (100.3, cmd(100.3 - 0.11, u=160.0)),  # just over 0.1 s
        (100.4, cmd(100.4 + 0.06, u=170.0)),  # 60 ms ahead
        (100.5, cmd(100.5 - 0.09, u=40.0)),  # 90 ms old: fresh enough
    ]
    world = _run(monkeypatch, tmp_path, arrivals, duration=1.0)
    assert [v for t, v in world.sets if v != CLOSED] == [ValveCurrents(40.0, 0.0)]
    st = _status(tmp_path)
    assert st["commands_stale"] == 2 and st["commands_future"] == 1
    assert st["commands_applied"] == 1


def test_a_future_dated_huge_seq_frame_does_not_block_later_genuine_ones(monkeypatch, tmp_path):
    # a frame stamped t_send = 1e11 with a huge seq, then a restarted central (seq from 0):
    # each later genuine command is applied
    arrivals = [(100.1, cmd(100.1, u=50.0, seq=7))]
    arrivals.append((100.15, cmd(1e11, u=190.0, seq=2**62)))
    arrivals += [(100.2 + 0.048 * k, cmd(100.2 + 0.048 * k, u=60.0 + k, seq=k)) for k in range(5)]
    world = _run(monkeypatch, tmp_path, arrivals, duration=1.0, actuator={"max_slew_mA_s": 0})
    inlets = [v.inlet_mA for t, v in world.sets if v != CLOSED]
    assert inlets == [50.0, 60.0, 61.0, 62.0, 63.0, 64.0]
    st = _status(tmp_path)
    assert st["commands_future"] == 1 and st["commands_applied"] == 6


def test_an_older_fresh_frame_after_a_newer_one_is_refused(monkeypatch, tmp_path):
    # both fresh, the second sent before the first: out of order, never applied
    arrivals = [(100.1, cmd(100.1, u=50.0, seq=1)), (100.12, cmd(100.05, u=90.0, seq=2))]
    world = _run(monkeypatch, tmp_path, arrivals, duration=1.0)
    assert [v.inlet_mA for t, v in world.sets if v != CLOSED] == [50.0]
    assert _status(tmp_path)["commands_out_of_order"] == 1


def test_valve_opening_is_slew_limited_closing_is_not(monkeypatch, tmp_path):
    ts = 0.048
    arrivals = [(100.0 + ts * k, cmd(100.0 + ts * k, u=190.0, seq=k)) for k in range(1, 8)]
    arrivals += [(100.0 + ts * 8, cmd(100.0 + ts * 8, u=-190.0, seq=8))]
    world = _run(monkeypatch, tmp_path, arrivals, duration=1.0)
    sets = [(100.0, CLOSED)] + [(t, v) for t, v in world.sets if t <= 100.0 + ts * 8]
    for (t0, v0), (t1, v1) in zip(sets, sets[1:], strict=False):
        for a, b in ((v0.inlet_mA, v1.inlet_mA), (v0.outlet_mA, v1.outlet_mA)):
            assert b - a <= 2000.0 * (t1 - t0) + 1e-9  # rises at most 2000 mA/s
    assert sets[1][1].inlet_mA == pytest.approx(2000.0 * ts)  # 96 mA at the first command
    assert max(v.inlet_mA for t, v in sets) == 190.0  # and it gets there
    t8, v8 = sets[-1]  # the reversal: the inlet closes at once, the outlet starts its ramp
    assert t8 == pytest.approx(100.0 + ts * 8)
    assert v8 == ValveCurrents(0.0, pytest.approx(2000.0 * ts))


def test_slew_limit():
    up = slew_limit(ValveCurrents(190.0, 0.0), CLOSED, 50.0)
    assert up == ValveCurrents(50.0, 0.0)
    assert slew_limit(CLOSED, ValveCurrents(190.0, 0.0), 1.0) == CLOSED  # closing: at once
    assert slew_limit(ValveCurrents(0.0, 150.0), ValveCurrents(100.0, 0.0), 20.0) == (
        ValveCurrents(0.0, 20.0)
    )
    assert slew_limit(ValveCurrents(190.0, 0.0), CLOSED, float("inf")).inlet_mA == 190.0


@pytest.mark.parametrize(
    "data,match",
    [
        ({"watchdog_s": 2.0}, r"actuator.watchdog_s expected 0.01..1 s, found 2.0"),
        ({"watchdog_s": 0.001}, r"actuator.watchdog_s expected 0.01..1 s"),
        ({"max_command_age_s": 0.0}, r"actuator.max_command_age_s expected 0 < v <= 1 s"),
        ({"max_command_age_s": 1.5}, r"actuator.max_command_age_s expected 0 < v <= 1 s"),
        ({"max_slew_mA_s": -1.0}, r"actuator.max_slew_mA_s expected 0..1e6 mA/s \(0: off\)"),
        ({"max_slew_mA_s": float("nan")}, r"actuator.max_slew_mA_s expected"),
    ],
)
def test_actuator_config_validation(data, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"actuator": data})


def test_actuator_config_defaults():
    a = config_from_dict({}).actuator
    assert (a.watchdog_s, a.max_command_age_s, a.max_slew_mA_s) == (0.25, 0.1, 2000.0)
    assert config_from_dict({"actuator": {"watchdog_s": 1.0}}).actuator.watchdog_s == 1.0
