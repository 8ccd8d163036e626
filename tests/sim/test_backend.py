"""Tests of the simulated valve backend (fusion_svc/sim/backend.py)."""

import pytest

from fusion_svc.actuator.valves import CLOSED, ValveCurrents
from fusion_svc.config import SimConfig
from fusion_svc.sim.backend import SimBackend
from fusion_svc.sim.world import WorldReader, world_path


def test_frozen_at_operating_point_until_started_then_real_time(fifo_dir):
    b = SimBackend(fifo_dir, SimConfig(), t0=10.0)
    world = WorldReader(world_path(fifo_dir))
    assert b.tick(20.0) == 0 and world.read().depth_mm == pytest.approx(700.0)
    b.start(20.0)
    b.set_valves(ValveCurrents(150.0, 0.0), 20.0)
    assert b.tick(20.0 + 10 * 0.048 + 1e-6) == 10  # catches up in whole periods
    assert world.read().depth_mm < 700.0 and world.read().inlet_mA == 150.0
    b.set_valves(CLOSED, 21.0)
    for k in range(1, 200):
        b.tick(21.0 + k * 0.048)
    assert world.read().depth_mm > 700.0  # closed valves: the head sinks (finite DC gain)
    b.close()
    assert world.read().inlet_mA == 0.0 and world.read().outlet_mA == 0.0


def test_it_is_a_valve_backend_that_acknowledges_and_faults_when_the_link_is_cut(fifo_dir):
    from fusion_svc.actuator.backend import ValveBackend, backend_report
    from fusion_svc.sim.backend import link_cut_path

    b = SimBackend(fifo_dir, SimConfig(), t0=10.0)
    world = WorldReader(world_path(fifo_dir))
    assert isinstance(b, ValveBackend)
    b.set_valves(ValveCurrents(120.0, 0.0), 10.1)
    assert backend_report(b) == (ValveCurrents(120.0, 0.0), None)
    link_cut_path(fifo_dir).touch()
    b.tick(10.2)  # found at the next call: the valves close (the agent's watchdog)
    applied, fault = backend_report(b)
    assert applied is None and "link cut" in fault
    assert world.read().inlet_mA == 0.0
    b.set_valves(ValveCurrents(150.0, 0.0), 10.3)  # nothing reaches the plant
    assert world.read().inlet_mA == 0.0 and b.applied is None
    link_cut_path(fifo_dir).unlink()
    b.set_valves(ValveCurrents(150.0, 0.0), 10.4)
    assert backend_report(b) == (ValveCurrents(150.0, 0.0), None)
    assert world.read().inlet_mA == 150.0
    b.close()
