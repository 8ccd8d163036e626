"""The reference depth central steers to: a fixed depth, or the first fused depth, plus a script.

``--ref-script 'T:OFF,T:OFF,...'``: from ``T`` seconds after the first fused estimate on, the
reference is the initial reference plus ``OFF`` mm (negative = closer to the camera = the head
is raised). Before the first ``T`` the offset is 0. The demo's script ``'20:-10,40:0'`` rests
20 s, raises the head 10 mm, and returns it at 40 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ConfigError

__all__ = ["RefScript", "parse_ref_script", "Reference"]


@dataclass(frozen=True, slots=True)
class RefScript:
    """Offset steps: ``steps`` = ((t_s, offset_mm), ...) sorted by time."""

    steps: tuple[tuple[float, float], ...] = ()

    def offset_mm(self, t_s: float) -> float:
        """Offset (mm) in force ``t_s`` seconds after the start."""
        off = 0.0
        for t, o in self.steps:
            if t_s >= t:
                off = o
            else:
                break
        return off


def parse_ref_script(spec: str) -> RefScript:
    """Parse ``'T:OFF,T:OFF,...'`` (seconds, mm); '' gives no steps.

    Raises :class:`ConfigError` naming the bad item.
    """
    steps = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        parts = item.split(":")
        try:
            if len(parts) != 2:
                raise ValueError
            t, off = float(parts[0]), float(parts[1])
        except ValueError:
            raise ConfigError(f"--ref-script: item {item!r} expected 'SECONDS:OFFSET_MM'") from None
        if not (math.isfinite(t) and t >= 0 and math.isfinite(off) and abs(off) <= 200):
            raise ConfigError(
                f"--ref-script: item {item!r} expected time >= 0 s and |offset| <= 200 mm"
            )
        steps.append((t, off))
    steps.sort()
    return RefScript(tuple(steps))


class Reference:
    """The reference over time. Holds the start (first fused estimate) once it is known.

    Parameters
    ----------
    base_mm : float or None, absolute initial reference, mm; None → the first fused depth
    script : offsets relative to the initial reference, in time since the first estimate
    """

    def __init__(self, base_mm: float | None = None, script: RefScript = RefScript()) -> None:
        if base_mm is not None and not (math.isfinite(base_mm) and 0 < base_mm < 10_000):
            raise ConfigError(f"reference: expected 0 < ref < 10000 mm, found {base_mm!r}")
        self.base_mm = base_mm
        self.script = script
        self.t0: float | None = None

    def at(self, t: float, est_mm: float) -> float:
        """Reference (mm) at time ``t`` (s); the first call fixes the start (and the base)."""
        if self.t0 is None:
            self.t0 = t
            if self.base_mm is None:
                self.base_mm = float(est_mm)
        return self.base_mm + self.script.offset_mm(t - self.t0)  # type: ignore[operator]

    @property
    def current_mm(self) -> float:
        """The initial reference, or 0.0 while still unknown."""
        return 0.0 if self.base_mm is None else float(self.base_mm)
