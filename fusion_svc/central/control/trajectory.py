"""The reference trajectory: a set-point change becomes a move limited in rate and acceleration.

The controller tracks ``r(t)``, not the set-point ``s``: a step of the set-point would ask
the valves for a current the patient feels as a jolt, and the controller's integrator would
wind up on an error no valve can remove at once. Each control period ``Δt`` the trajectory
``(r, ṙ)`` moves toward ``s`` with ``|ṙ| ≤ v_max`` and ``|r̈| ≤ a_max``, braking in time to
stop at ``s`` (a trapezoidal velocity profile; a triangular one for short moves)::

    ṙ_want = sign(s − r) · min(v_max, a_max (√(Δt²/4 + 2 |s − r|/a_max) − Δt/2))
    ṙ ← ṙ + clip(ṙ_want − ṙ, −a_max Δt, a_max Δt)
    r ← r + ṙ Δt,   and r = s once it is reached (ṙ = 0 as soon as one step can stop it)

A move of ``D`` mm takes ``D/v_max + v_max/a_max`` s when ``D ≥ v_max²/a_max``
(``2 √(D/a_max)`` when shorter). Pure: :meth:`Trajectory.step` returns a new state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ConfigError

__all__ = ["REPLAN_HOLD_TICKS", "TrajectoryState", "Trajectory"]

#: control periods: a hold of the valves at least this long (an e-stop, the cameras lost) is
#: followed by a move planned again at rest from where the head is (the core's trajectory,
#: :class:`~.lqi.LQIController`'s reference model, a refit's plan); a shorter one lets the plan
#: go on where it waited. A head moving along the plan, restarted at rest, overshot by some
#: 4 mm after one held tick; one that went on waiting overshot by about 0.2 mm per held tick
#: and the re-plan about 2.3 mm whatever the hold's length (the bench's raise, noise-free;
#: decisions §4g)
REPLAN_HOLD_TICKS = 12


@dataclass(frozen=True, slots=True)
class TrajectoryState:
    """r_mm : the reference now, mm; v_mm_s : its rate, mm/s."""

    r_mm: float
    v_mm_s: float = 0.0


class Trajectory:
    """The rate- and acceleration-limited move of the module docstring.

    Parameters
    ----------
    v_max_mm_s : float, mm/s, the largest rate of the reference (> 0)
    a_max_mm_s2 : float, mm/s², the largest acceleration of the reference (> 0)
    """

    def __init__(self, *, v_max_mm_s: float, a_max_mm_s2: float) -> None:
        for name, v in (("v_max_mm_s", v_max_mm_s), ("a_max_mm_s2", a_max_mm_s2)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"trajectory: {name} expected a finite number > 0, found {v!r}")
        self.v_max = float(v_max_mm_s)
        self.a_max = float(a_max_mm_s2)

    def duration_s(self, distance_mm: float) -> float:
        """How long a move of ``distance_mm`` from rest to rest takes, s."""
        d = abs(distance_mm)
        if d >= self.v_max**2 / self.a_max:
            return d / self.v_max + self.v_max / self.a_max
        return 2.0 * math.sqrt(d / self.a_max)

    def step(self, state: TrajectoryState, target_mm: float, dt: float) -> TrajectoryState:
        """The trajectory ``dt`` s later, moving toward ``target_mm`` (``dt`` ≥ 0)."""
        if not dt > 0:
            return state
        gap = target_mm - state.r_mm
        dv = self.a_max * dt
        if abs(gap) <= 0.5 * dv * dt and abs(state.v_mm_s) <= dv:
            return TrajectoryState(float(target_mm), 0.0)
        # the fastest rate from which a stop at the target is still possible in steps of dt
        brake = self.a_max * (math.sqrt(0.25 * dt * dt + 2.0 * abs(gap) / self.a_max) - 0.5 * dt)
        want = math.copysign(min(self.v_max, brake), gap)
        v = state.v_mm_s + min(max(want - state.v_mm_s, -dv), dv)
        r = state.r_mm + v * dt
        if (target_mm - r) * gap <= 0:  # reached or crossed the target: stop there, braking
            return TrajectoryState(float(target_mm), 0.0 if abs(state.v_mm_s) <= dv else v)
        return TrajectoryState(r, v)

    def settled(self, state: TrajectoryState, target_mm: float) -> bool:
        """Whether the trajectory has arrived at ``target_mm`` and stopped."""
        return state.r_mm == target_mm and state.v_mm_s == 0.0
