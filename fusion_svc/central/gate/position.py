"""The beam held on position: the head out of tolerance, moving, or not yet settled.

With ``e = d̂ − s`` (the fused depth against the set-point, mm) and ``σ = √P_dd`` the fused
depth's claimed standard deviation, each tick:

- **position**: the head is out of tolerance when ``|e| − z σ > tol``: the error exceeds the
  tolerance by more than ``z`` standard deviations of the estimate, so the noise of the
  estimate alone does not hold the beam (``z`` trades hold latency against false holds; the
  figures are ``bench control``'s). Once held, the hold stays until ``|e| ≤ tol`` has held for
  ``settle_s`` (hysteresis: a head hovering at the edge does not toggle the beam).
- **settling**: while the reference trajectory moves to a new set-point, and after it arrives
  until ``|e| ≤ tol`` has held for ``settle_s``.
- **startup**: after a (re)start, until ``|e| ≤ tol`` has held for ``settle_s``.

Pure: the estimate, the set-point and the time come in; :meth:`PositionGate.update` returns
the reason the beam is held ('' when it is not).
"""

from __future__ import annotations

import math

from ...errors import ConfigError

__all__ = ["PositionGate"]


class PositionGate:
    """The position, settling and start-up holds of the module docstring.

    Parameters
    ----------
    tolerance_mm : float, mm, the clinical tolerance on ``|d − s|`` (> 0)
    z : float, standard deviations of the estimate the error must exceed the tolerance by
        before the beam is held for position (≥ 0)
    settle_s : float, s, how long the head must stay within the tolerance before a hold ends
        (≥ 0)
    """

    def __init__(self, *, tolerance_mm: float, z: float, settle_s: float) -> None:
        for name, v, lo in (
            ("tolerance_mm", tolerance_mm, 0.0),
            ("z", z, None),
            ("settle_s", settle_s, None),
        ):
            ok = (
                isinstance(v, (int, float))
                and math.isfinite(v)
                and (v > lo if lo is not None else v >= 0)
            )
            if not ok:
                raise ConfigError(
                    f"position gate: {name} expected a finite number "
                    f"{'> 0' if lo is not None else '>= 0'}, found {v!r}"
                )
        self.tol, self.z, self.settle_s = float(tolerance_mm), float(z), float(settle_s)
        self.held: str = "startup"  # the hold in force: startup | settling | position | ''
        self._inside_since: float | None = None

    def reset(self) -> None:
        """A (re)start: the beam is held until the head has settled in tolerance."""
        self.held, self._inside_since = "startup", None

    def update(
        self, t: float, est_mm: float, sd_mm: float, setpoint_mm: float, *, moving: bool
    ) -> str:
        """The reason the beam is held at ``t`` (s), '' when it is not.

        est_mm, sd_mm : the fused depth and its standard deviation, mm
        setpoint_mm : the set-point, mm (not the trajectory toward it)
        moving : whether the reference trajectory is still moving toward the set-point
        """
        e = est_mm - setpoint_mm
        inside = abs(e) <= self.tol
        self._inside_since = (
            (t if self._inside_since is None else self._inside_since) if inside else None
        )
        settled = inside and t - self._inside_since >= self.settle_s  # type: ignore[operator]
        if moving:
            self.held = "settling"
        elif abs(e) - self.z * sd_mm > self.tol:
            self.held = "position"
        elif self.held and settled:
            self.held = ""
        if not self.held:
            return ""
        what = {
            "startup": "startup: not yet settled in tolerance after the start",
            "settling": "settling: moving to the set-point"
            if moving
            else "settling: not yet settled in tolerance after the move",
            "position": "position: head out of tolerance",
        }[self.held]
        return f"{what} (|fused − set-point| = {abs(e):.2f} mm, tolerance {self.tol:g} mm)"
