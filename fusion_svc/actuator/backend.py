"""What the actuator loop calls on a valve backend (the sim plant, the myRIO).

:class:`ValveBackend` is the whole interface (STYLE rule 14): the loop calls nothing else.
Beside the commands it declares what the backend *knows*: :attr:`~ValveBackend.applied`, the
currents the hardware last acknowledged (None: unknown), and :attr:`~ValveBackend.fault`, why
it is not applying (None: it is). The actuator reports ``applied``, never what it commanded,
as applied; a ``fault`` puts it in state ``fault`` (valves to safe, retried with backoff) and
central holds the beam.

:func:`backend_report` reads the two properties so that a backend that cannot answer (one
without them yet, or one whose property raises) reads as a fault, never as healthy.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .valves import ValveCurrents

__all__ = ["ValveBackend", "backend_report"]


@runtime_checkable
class ValveBackend(Protocol):
    """A valve output stage driven by the actuator loop (times: monotonic seconds)."""

    name: str

    def start(self, t: float) -> None:
        """The controller has taken over (the first ``track`` command), at time ``t``."""

    def set_valves(self, currents: ValveCurrents, t: float) -> None:
        """Drive the two valves with ``currents`` (mA) now; must not block for long."""

    def tick(self, t: float) -> int:
        """Do the backend's periodic work up to time ``t``; returns steps taken."""

    @property
    def next_tick(self) -> float:
        """When :meth:`tick` wants to be called next, monotonic s."""

    @property
    def applied(self) -> ValveCurrents | None:
        """The currents the output stage last acknowledged as applied; None: unknown."""

    @property
    def fault(self) -> str | None:
        """Why the backend is not applying the currents it is given (None: it is)."""

    def close(self) -> None:
        """Leave the valves closed and release the output stage."""


def backend_report(backend: ValveBackend) -> tuple[ValveCurrents | None, str | None]:
    """``(applied, fault)`` of ``backend``. A backend whose properties raise (or lack them)
    is reported as a fault with applied unknown: the safe reading."""
    try:
        applied, fault = backend.applied, backend.fault
    except Exception as exc:  # any failure to say what it applies is a fault
        return None, f"backend {backend.name} cannot report what it applies ({type(exc).__name__})"
    if applied is not None and not isinstance(applied, ValveCurrents):
        return None, f"backend {backend.name} reported applied = {applied!r}, not currents"
    return applied, (None if fault is None else str(fault)[:200])
