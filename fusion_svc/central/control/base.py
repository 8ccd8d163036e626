"""The interface every controller offers central's core.

A controller is pure: :meth:`Controller.step` takes the state it returned last, the fused
depth and the reference to track, and returns the command with the next state;
:meth:`Controller.hold` advances its state over a period with the valves closed.
Controllers: :class:`~.lqg.LQGController` (``paper-lqg``, the published design) and
:class:`~.lqi.LQIController` (``lqi``: integral action, anti-windup).
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["ControlOutput", "Controller", "CONTROLLERS"]

#: the controller names ``central.controller`` / ``--controller`` accept
CONTROLLERS = ("paper-lqg", "lqi")


class ControlOutput(Protocol):
    """One step's result: ``u_mA`` (the signed command, mA, after the limits) and ``state``
    (to pass to the next step)."""

    u_mA: float
    state: Any


class Controller(Protocol):
    """A control law of the bladder. Pure: no I/O, time is the step count."""

    def initial_state(self, *, u0_mA: float | None = None) -> Any:
        """The state before any measurement; ``u0_mA``: the current the valves apply now, to
        start from without a jump (None: unknown)."""

    def step(self, state: Any, y_mm: float | None, ref_mm: float) -> ControlOutput:
        """One control period with the fused depth ``y_mm`` (mm) and the reference ``ref_mm``."""

    def hold(self, state: Any) -> Any:
        """One period with the valves closed and no measurement."""

    def beam_hold_reason(self, state: Any) -> str:
        """Why the beam must be held because of what the controller itself is doing (e.g. a
        commissioning test moving the head), or '' (the tracking controllers: never)."""

    def describe(self) -> dict[str, Any]:
        """Gains and poles as plain values (logs and status files)."""
