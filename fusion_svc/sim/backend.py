"""The simulated testbed's valve backend: drives the bladder plant and publishes the world state.

The plant is stepped at its model period in real (monotonic) time; if the loop falls behind it
catches up with several steps, so simulated time never drifts from the clock the cameras use.

It implements :class:`~fusion_svc.actuator.backend.ValveBackend`: the plant acknowledges
every current it is given (:attr:`SimBackend.applied`), except while the file
``<fifo-dir>/sim-link-cut`` exists (:data:`LINK_CUT_FLAG`: the fault suite's "myRIO link cut"):
then nothing reaches the plant, the valves close as the myRIO agent's own watchdog would
close them, ``applied`` is unknown and :attr:`SimBackend.fault` says why.

The actuator reaches this module only by name (:func:`fusion_svc.actuator.loop.make_backend`
imports it when the backend is ``sim``), so the product imports nothing of the sim.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..actuator.valves import CLOSED, ValveCurrents
from ..config import SimConfig
from .plant import plant_from_config
from .world import WorldState, WorldWriter, world_path

__all__ = ["SimBackend", "LINK_CUT_FLAG", "link_cut_path"]

#: while a file of this name is in the pipe directory, the simulated link to the valves is cut
LINK_CUT_FLAG = "sim-link-cut"


def link_cut_path(fifo_dir: str | os.PathLike) -> Path:
    """Path of the simulated link-cut flag in a pipe directory."""
    return Path(fifo_dir) / LINK_CUT_FLAG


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
        self._cut_path = link_cut_path(fifo_dir)
        self._fault: str | None = None
        self.world = WorldWriter(world_path(fifo_dir))
        self._publish(t0)

    @property
    def applied(self) -> ValveCurrents | None:
        """The currents the plant has (None while the simulated link is cut)."""
        return None if self._fault else self.currents

    @property
    def fault(self) -> str | None:
        """Why the currents do not reach the plant (the simulated link cut), or None."""
        return self._fault

    def _link(self, t: float) -> bool:
        """Whether the simulated link is up; when it goes down the valves close."""
        cut = os.path.lexists(self._cut_path)
        if cut and self._fault is None:
            self._fault = f"simulated link cut ({self._cut_path} exists)"
            self.currents = CLOSED  # the agent's watchdog closes them
            self._publish(t)
        elif not cut:
            self._fault = None
        return not cut

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        """Apply driver currents now (they act from the next plant step); not while the
        simulated link is cut."""
        if self._link(t):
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
        self._link(t)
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
        self.currents = CLOSED
        self._publish(self._t0 + self._steps * self.ts)
        self.world.close()
