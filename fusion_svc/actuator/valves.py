"""Valve mapping and limits: one signed command current → the two valve driver currents.

``u_mA > 0`` inflates through the inlet valve (C/AO0 on the myRIO), ``u_mA < 0`` deflates
through the outlet valve (C/AO1, vacuum side); the other valve is closed. Currents are clamped
to the drivers' limits. ``hold`` closes both valves (the bladder keeps its air); ``vent`` opens the
outlet fully to let the head down to rest. :func:`slew_limit` bounds how fast a valve opens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

__all__ = ["ValveCurrents", "ValveLimits", "CLOSED", "map_command", "slew_limit"]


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


def map_command(
    u_mA: float,
    mode: str,
    limits: ValveLimits,
    *,
    linearise: Callable[[float], float] | None = None,
) -> ValveCurrents:
    """Valve currents for a command.

    Parameters
    ----------
    u_mA : float, mA, signed command (ignored unless ``mode == 'track'``)
    mode : ``track`` | ``hold`` | ``vent``
    limits : driver current limits
    linearise : the inverse of an identified valve map ``v = f(u)`` (a Hammerstein model's
        input nonlinearity, :meth:`~fusion_svc.model.DeadBandSaturation.inverse`), or None.
        With it, ``u_mA`` is the flow-equivalent current the controller wants and the valve
        gets ``f⁻¹(u_mA)``: the controller sees a linear valve, dead band and all

    A non-finite ``u_mA`` or an unknown mode closes both valves (never trust a bad number).
    """
    if mode == "hold":
        return CLOSED
    if mode == "vent":
        return ValveCurrents(0.0, limits.max_outlet_mA)
    if mode != "track" or not math.isfinite(u_mA):
        return CLOSED
    if linearise is not None:
        u_mA = float(linearise(u_mA))
        if not math.isfinite(u_mA):
            return CLOSED
    if u_mA >= 0.0:
        return ValveCurrents(min(u_mA, limits.max_inlet_mA), 0.0)
    return ValveCurrents(0.0, min(-u_mA, limits.max_outlet_mA))


def slew_limit(target: ValveCurrents, previous: ValveCurrents, max_rise_mA: float) -> ValveCurrents:
    """``target``, with each valve's current rising at most ``max_rise_mA`` above ``previous``.

    Only opening is limited: a current that falls (a valve closing, hold, the watchdog) gets
    its target at once, closing being the safe direction. As both valves are never open
    together in a target, the one closing drops to 0 while the other ramps. ``max_rise_mA``
    is the slew rate times the time since ``previous`` was applied (``math.inf``: no limit).
    """

    def one(t: float, p: float) -> float:
        return min(t, p + max_rise_mA) if t > p else t

    return ValveCurrents(
        one(target.inlet_mA, previous.inlet_mA), one(target.outlet_mA, previous.outlet_mA)
    )
