"""The simulated testbed's valve backend: drives the bladder plant and publishes the world state.

The plant is stepped at its model period in real (monotonic) time; if the loop falls behind it
catches up with several steps, so simulated time never drifts from the clock the cameras use.

The actuator reaches this module only by name (:func:`fusion_svc.actuator.loop.make_backend`
imports it when the backend is ``sim``), so the product imports nothing of the sim.
"""

from __future__ import annotations

import os

from ..actuator.valves import CLOSED, ValveCurrents
from ..config import SimConfig
from .plant import plant_from_config
from .world import WorldState, WorldWriter, world_path

__all__ = ["SimBackend"]


class SimBackend:
    """Valves → :class:`~fusion_svc.sim.plant.BladderPlant` → shared world state.

    The plant starts at its operating point (``rest_mm`` with ``rest_current_mA`` flowing) and
    stays frozen there until :meth:`start` (the actuator calls it on the first ``track`` command):
    the testbed as the operator leaves it, inflated by hand, before the controller connects.
    From then on it runs in real time, and closed valves (hold, watchdog) let the head sink
    toward the zero-flow depth as the identified model says.
    """

    name = "sim"

    def __init__(self, fifo_dir: str | os.PathLike, sim: SimConfig, *, t0: float) -> None:
        self.plant = plant_from_config(sim)
        self.ts = self.plant.model.ts
        self.state = self.plant.rest_state()
        self.currents = CLOSED
        self._t0 = t0
        self._steps = 0
        self.started = False
        self.world = WorldWriter(world_path(fifo_dir))
        self._publish(t0)

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        """Apply driver currents now (they act from the next plant step)."""
        self.currents = currents
        self._publish(t)

    def start(self, t: float) -> None:
        """Let the plant run from time ``t`` on (idempotent)."""
        if not self.started:
            self.started = True
            self._t0 = t
            self._steps = 0

    def tick(self, t: float) -> int:
        """Step the plant up to time ``t``; returns the number of steps taken."""
        if not self.started:
            self._t0 = t - (t - self._t0) % self.ts  # keep ticking on the grid, frozen
            return 0
        due = int((t - self._t0) / self.ts) - self._steps
        for _ in range(max(due, 0)):
            self.state = self.plant.step(self.state, self.currents.signed_mA)
            self._steps += 1
        if due > 0:
            self._publish(t)
        return max(due, 0)

    @property
    def next_tick(self) -> float:
        return self._t0 + (self._steps + 1) * self.ts

    def _publish(self, t: float) -> None:
        c = self.currents
        self.world.write(
            WorldState(
                t=t,
                depth_mm=self.state.depth_mm,
                u_cmd_mA=c.signed_mA,
                u_eff_mA=self.plant.valve.effective(c.signed_mA),
                inlet_mA=c.inlet_mA,
                outlet_mA=c.outlet_mA,
            )
        )

    def close(self) -> None:
        """Leave the valves closed."""
        self.set_valves(CLOSED, self._t0 + self._steps * self.ts)
        self.world.close()
