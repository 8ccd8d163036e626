"""The bladder plant: the testbed's published identified model plus what it lacks.

Linear part (published, Ts = 0.048 s; y in metres, u in mA)::

    x(k+1) = A x(k) + B u_eff(k),   y(k) = C x(k)

    A = [[0, 1], [-0.9883, 1.988]],  B = [-3.03e-7, -4.254e-7]ᵀ,  C = [1, 0]

with DC gain C (I − A)⁻¹ B ≈ −0.42 mm/mA (more inlet current, head closer to the camera).
The head depth is ``d = d₀ + 1000·y`` mm, where ``d₀`` is the depth with no flow; it is chosen
so that the operating point (``rest_current_mA``) holds the head at ``rest_mm``.

What the linear model lacks, and the real testbed showed:

- inlet valve dead band: below ``dead_band_mA`` the valve does not open (no flow);
- inlet saturation: above ``saturation_mA`` the flow grows no more;
- the outlet (vacuum side, negative commands) saturates at ``saturation_mA`` too;
- limited travel: the head stays within ``[d₀ − travel, d₀]`` (bladder empty at ``d₀``), or
  ``[d₀, d₀ + travel]`` for a model whose gain is positive (the one fitted to the real runs,
  ``config/sim-testbed.toml``: inflating takes the head away from the camera);
- optionally a leak: a constant deflating flow ``ℓ`` (flow-equivalent mA) whatever the valves
  do, ``u_eff = valve(u) − ℓ``; the operating point is the leak-free plant's, so a leaking
  plant started at :meth:`BladderPlant.rest_state` sinks by ``|dc gain|·ℓ``.

Inside the valve's working band the linear model is exact, so the controller's model is right
there and wrong near the edges: the steady-state offset the real testbed showed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import SimConfig
from ..model import PUBLISHED, LinearModel, load_model, travel_range_mm

__all__ = ["Valve", "PlantState", "BladderPlant", "plant_from_config"]


@dataclass(frozen=True, slots=True)
class Valve:
    """Static valve map from commanded signed current to the flow-equivalent current, mA."""

    dead_band_mA: float = 60.0
    saturation_mA: float = 190.0
    #: 0: the valve opens at the dead band straight to that flow; 1: the flow grows from 0
    #: there (``max(0, u − dead band)``); the map of :class:`fusion_svc.model.DeadBandSaturation`
    jump: float = 0.0

    def effective(self, u_mA: float) -> float:
        """Flow-equivalent current: 0 in the inlet dead band, clipped at saturation (less
        ``jump · dead_band_mA`` above the dead band)."""
        if u_mA >= 0.0:
            if u_mA < self.dead_band_mA:
                return 0.0
            return min(u_mA, self.saturation_mA) - self.jump * self.dead_band_mA
        return max(u_mA, -self.saturation_mA)


@dataclass(frozen=True, slots=True)
class PlantState:
    """x : model state (m); depth_mm : true head depth; u_eff_mA : flow-equivalent input."""

    x: np.ndarray
    depth_mm: float
    u_eff_mA: float


class BladderPlant:
    """The simulated bladder. Pure: :meth:`step` returns a new state; time is the step count.

    Parameters
    ----------
    model : the linear part (default :data:`PUBLISHED`; any :class:`LinearModel` whose input is
        the flow-equivalent current in mA, e.g. ``sim.model``'s file)
    valve : the inlet/outlet nonlinearity
    rest_mm, rest_current_mA : the operating point (head at ``rest_mm`` with that inlet current)
    travel_mm : bladder travel below the zero-flow depth
    leak_mA : float, mA (>= 0), a constant deflating flow, flow-equivalent current, subtracted
        from the valves' flow at every step (0: no leak)
    """

    def __init__(
        self,
        *,
        model: LinearModel = PUBLISHED,
        valve: Valve = Valve(),
        rest_mm: float = 700.0,
        rest_current_mA: float = 100.0,
        travel_mm: float = 80.0,
        leak_mA: float = 0.0,
    ) -> None:
        if not (np.isfinite(leak_mA) and leak_mA >= 0.0):
            raise ValueError(f"leak_mA: expected a finite number >= 0 mA, found {leak_mA!r}")
        self.model = model
        self.valve = valve
        self.rest_mm = rest_mm
        self.rest_current_mA = rest_current_mA
        g = 1000.0 * model.dc_gain_m_per_mA
        self._limits = travel_range_mm(
            rest_mm=rest_mm,
            rest_flow_mA=valve.effective(rest_current_mA),
            dc_gain_mm_per_mA=g,
            travel_mm=travel_mm,
        )
        self.zero_flow_mm = rest_mm - g * valve.effective(rest_current_mA)
        self.travel_mm = travel_mm
        self.leak_mA = float(leak_mA)

    @property
    def limits_mm(self) -> tuple[float, float]:
        """(closest, farthest) head depth the bladder allows
        (:func:`fusion_svc.model.travel_range_mm`)."""
        return self._limits

    def depth(self, x: np.ndarray) -> float:
        return self.zero_flow_mm + 1000.0 * float((self.model.C @ x).item())

    def rest_state(self) -> PlantState:
        """Steady state at the operating point (of the leak-free plant)."""
        u = self.valve.effective(self.rest_current_mA)
        x = self.model.steady_state(u)
        return PlantState(x=x, depth_mm=self.depth(x), u_eff_mA=u)

    def step(self, state: PlantState, u_mA: float) -> PlantState:
        """Advance one period ``model.ts`` with commanded signed current ``u_mA``."""
        u = self.valve.effective(u_mA) - self.leak_mA
        x = self.model.A @ state.x + self.model.B[:, 0] * u
        d = self.depth(x)
        lo, hi = self.limits_mm
        if not lo <= d <= hi:
            # the bladder is empty or fully stretched: the head stops there, at rest — the
            # state becomes the model's steady state at that depth, so any input that would
            # hold a depth inside the travel moves it away from the stop at once
            d = min(max(d, lo), hi)
            y = (d - self.zero_flow_mm) / 1000.0
            x = self.model.steady_state(y / self.model.dc_gain_m_per_mA)
        return PlantState(x=x, depth_mm=d, u_eff_mA=u)


def plant_from_config(sim: SimConfig) -> BladderPlant:
    """The sim's plant from its configuration: ``sim.model`` ('' → :data:`PUBLISHED`, else the
    file's linear part, read by :func:`fusion_svc.model.load_model`), the valve
    (``dead_band_mA``, ``saturation_mA``, ``valve_jump``), the operating point and the travel."""
    return BladderPlant(
        model=load_model(sim.model) if sim.model else PUBLISHED,
        valve=Valve(sim.dead_band_mA, sim.saturation_mA, sim.valve_jump),
        rest_mm=sim.rest_mm,
        rest_current_mA=sim.rest_current_mA,
        travel_mm=sim.travel_mm,
    )
