"""Valve mapping and limits: one signed command current → the two valve driver currents.

``u_mA > 0`` inflates through the inlet valve (C/AO0 on the myRIO), ``u_mA < 0`` deflates
through the outlet valve (C/AO1, vacuum side); the other valve is closed. Currents are clamped
to the drivers' limits. ``hold`` closes both valves (the bladder keeps its air); ``vent`` opens the
outlet fully to let the head down to rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ValveCurrents", "ValveLimits", "CLOSED", "map_command"]


@dataclass(frozen=True, slots=True)
class ValveCurrents:
    """inlet_mA, outlet_mA : driver currents, mA, both >= 0."""

    inlet_mA: float
    outlet_mA: float

    @property
    def signed_mA(self) -> float:
        """The equivalent signed command: inlet positive, outlet negative."""
        return self.inlet_mA - self.outlet_mA


CLOSED = ValveCurrents(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ValveLimits:
    max_inlet_mA: float = 190.0
    max_outlet_mA: float = 190.0


def map_command(u_mA: float, mode: str, limits: ValveLimits) -> ValveCurrents:
    """Valve currents for a command.

    Parameters
    ----------
    u_mA : float, mA, signed command (ignored unless ``mode == 'track'``)
    mode : ``track`` | ``hold`` | ``vent``
    limits : driver current limits

    A non-finite ``u_mA`` or an unknown mode closes both valves (never trust a bad number).
    """
    if mode == "hold":
        return CLOSED
    if mode == "vent":
        return ValveCurrents(0.0, limits.max_outlet_mA)
    if mode != "track" or not math.isfinite(u_mA):
        return CLOSED
    if u_mA >= 0.0:
        return ValveCurrents(min(u_mA, limits.max_inlet_mA), 0.0)
    return ValveCurrents(0.0, min(-u_mA, limits.max_outlet_mA))
