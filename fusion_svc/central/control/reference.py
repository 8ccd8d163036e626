"""The reference depth central steers to: a fixed depth, or the first fused depth, plus a script;
and the limits every set-point obeys.

``--ref-script 'T:OFF,T:OFF,...'``: from ``T`` seconds after the first fused estimate on, the
reference is the initial reference plus ``OFF`` mm (negative = closer to the camera = the head
is raised). Before the first ``T`` the offset is 0. The demo's script ``'20:-10,40:0'`` rests
20 s, raises the head 10 mm, and returns it at 40 s.

A set-point at run time (the ``setpoint`` pipe: :meth:`Reference.change`) is absolute or
relative to the set-point in force; once one is accepted it replaces the script from then on.

Limits (:class:`SetpointLimits`). Every set-point ``s`` — the initial one, each script item's,
each run-time one — must lie in the allowed range, by default the bladder's travel
(:func:`fusion_svc.model.travel_range_mm`)::

    s_min ≤ s ≤ s_max,        [s_min, s_max] = [d₀ − travel, d₀]

(``d₀`` the zero-flow depth, where the empty bladder leaves the head: a set-point beyond it or
past the full bladder cannot be reached, and the controller would saturate against the stop),
and each *change* of the set-point, from the one in force ``s⁻``, is at most the largest step::

    |s − s⁻| ≤ Δs_max

The initial set-point (``--ref-mm``, ``central.ref_mm``, or a script item at 0 s) is not a
change: only the range bounds it. A set-point breaking a limit is refused with
:class:`~fusion_svc.errors.SetpointRefused` naming the limit and the value — never clipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ConfigError, SetpointRefused

__all__ = [
    "RefScript",
    "parse_ref_script",
    "SetpointLimits",
    "check_script",
    "Reference",
]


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


@dataclass(frozen=True, slots=True)
class SetpointLimits:
    """What a set-point may be (the module docstring's limits).

    Attributes
    ----------
    min_mm, max_mm : float, mm, the allowed set-points, depth along the v2 optical axis
        (``central.setpoint_min_mm`` / ``setpoint_max_mm``; by default the bladder's travel)
    max_step_mm : float, mm, the largest change of the set-point one request or one script
        item may make (``central.setpoint_max_step_mm``)
    """

    min_mm: float
    max_mm: float
    max_step_mm: float

    def __post_init__(self) -> None:
        lo, hi, step = self.min_mm, self.max_mm, self.max_step_mm
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ConfigError(
                f"set-point limits: expected finite 0 < setpoint_min_mm < setpoint_max_mm, "
                f"found [{lo!r}, {hi!r}] mm"
            )
        if not (math.isfinite(step) and step > 0):
            raise ConfigError(
                f"set-point limits: setpoint_max_step_mm expected a finite number > 0, "
                f"found {step!r}"
            )

    def check(
        self, value_mm: float, *, current_mm: float | None = None, what: str = "set-point"
    ) -> float:
        """``value_mm`` if it is allowed, else raise :class:`SetpointRefused`.

        Parameters
        ----------
        value_mm : float, mm, the requested set-point
        current_mm : float or None, mm, the set-point in force; None: this is the initial
            set-point, bounded by the range only
        what : how the message names the value (``'set-point'``, ``"script item '20:-10'"``)
        """
        v = float(value_mm)
        if not math.isfinite(v):
            raise SetpointRefused(
                f"{what}: expected a finite depth, found {v!r}", limit="finite", value_mm=v
            )
        out_of_range = not self.min_mm <= v <= self.max_mm
        move_mm = None if current_mm is None else v - current_mm
        too_far = move_mm is not None and abs(move_mm) > self.max_step_mm
        if not (out_of_range or too_far):
            return v
        broken = []  # each limit it breaks: the message names all of them
        if out_of_range:
            broken.append(
                f"is outside the bladder's travel: allowed [{self.min_mm:.1f}, "
                f"{self.max_mm:.1f}] mm (central.setpoint_min_mm, central.setpoint_max_mm)"
            )
        if too_far:
            broken.append(
                f"moves {move_mm:+.1f} mm from the set-point {current_mm:g} mm: beyond "
                f"the largest step, {self.max_step_mm:g} mm (central.setpoint_max_step_mm)"
            )
        raise SetpointRefused(
            f"{what} {v:g} mm {', and '.join(broken)}",
            limit="range" if out_of_range else "step",
            value_mm=v,
        )


def check_script(
    script: RefScript, limits: SetpointLimits, *, base_mm: float | None = None
) -> None:
    """Check a script's set-points against ``limits``; raise :class:`SetpointRefused` naming
    the first item that breaks one.

    Each item's change from the offset before it (0 before the first item) is at most the
    largest step; an item at 0 s sets the initial set-point and is not a change. With the
    initial reference ``base_mm`` known, each ``base_mm + offset`` must lie in the range;
    while it is not (it will be the first fused depth), the offsets' spread — 0 included while
    it is in force before the first item — must fit in the range's width, so that some start
    allows them all (:meth:`Reference.at` checks the actual one once it is known).
    """
    by_time: dict[float, float] = {}
    for t, off in script.steps:  # sorted; of two items at one time the later one holds
        by_time[t] = off
    items = sorted(by_time.items())
    prev: float | None = None if items and items[0][0] == 0 else 0.0
    for t, off in items:
        name = f"script item '{t:g}:{off:g}'"
        if base_mm is not None:
            limits.check(
                base_mm + off,
                current_mm=None if prev is None else base_mm + prev,
                what=f"{name}: set-point",
            )
        elif prev is not None and abs(off - prev) > limits.max_step_mm:
            raise SetpointRefused(
                f"{name} moves {off - prev:+g} mm from the offset before it ({prev:g} mm): "
                f"beyond the largest step, {limits.max_step_mm:g} mm "
                "(central.setpoint_max_step_mm)",
                limit="step",
                value_mm=math.nan,
            )
        prev = off
    offsets = [off for _, off in items] + ([0.0] if not items or items[0][0] > 0 else [])
    width = limits.max_mm - limits.min_mm
    if base_mm is None and max(offsets) - min(offsets) > width:
        raise SetpointRefused(
            f"script offsets span {min(offsets):g}..{max(offsets):g} mm: wider than the "
            f"bladder's travel, {width:.1f} mm (central.setpoint_min_mm, "
            "central.setpoint_max_mm)",
            limit="range",
            value_mm=math.nan,
        )


class Reference:
    """The reference over time. Holds the start (first fused estimate) once it is known.

    Parameters
    ----------
    base_mm : float or None, absolute initial reference, mm; None → the first fused depth
    script : offsets relative to the initial reference, in time since the first estimate
    limits : the set-point limits (None: none, for tests and benches that need none).
        :func:`~fusion_svc.central.build.build_core` checks ``base_mm`` and ``script``
        against them at start-up; with ``base_mm`` None the script's set-points are checked
        once the first fused depth fixes the base, and a script that breaks a limit there is
        dropped (the set-point stays the first fused depth) and kept in
        :attr:`script_refusal`

    Attributes
    ----------
    t0 : float or None, s, the time of the first fused estimate
    script_refusal : the :class:`SetpointRefused` that dropped the script, or None
    """

    def __init__(
        self,
        base_mm: float | None = None,
        script: RefScript = RefScript(),
        *,
        limits: SetpointLimits | None = None,
    ) -> None:
        if base_mm is not None and not (math.isfinite(base_mm) and 0 < base_mm < 10_000):
            raise ConfigError(f"reference: expected 0 < ref < 10000 mm, found {base_mm!r}")
        self.base_mm = base_mm
        self.script = script
        self.limits = limits
        self.t0: float | None = None
        self.script_refusal: SetpointRefused | None = None
        self._override: float | None = None  # the run-time set-point, once one is accepted

    def at(self, t: float, est_mm: float) -> float:
        """Reference (mm) at time ``t`` (s); the first call fixes the start (and the base)."""
        if self.t0 is None:
            self.t0 = t
            if self.base_mm is None:
                self.base_mm = float(est_mm)
                self._check_script_at_base()
        if self._override is not None:
            return self._override
        return self.base_mm + self.script.offset_mm(t - self.t0)  # type: ignore[operator]

    def change(self, t: float, *, ref_mm: float | None = None, by_mm: float | None = None) -> float:
        """Move the set-point at time ``t`` (s): to ``ref_mm``, or by ``by_mm`` from the one in
        force (mm; exactly one). Returns the new set-point, mm; it replaces the script from
        then on.

        Raises :class:`SetpointRefused` (the set-point unchanged) when the new one breaks a
        limit, or when there is no set-point yet to move from: before the first fused
        estimate with no initial reference.
        """
        if (ref_mm is None) == (by_mm is None):
            raise ValueError(
                f"Reference.change: expected exactly one of ref_mm, by_mm, found "
                f"ref_mm={ref_mm!r}, by_mm={by_mm!r}"
            )
        current = self._current(t)
        if current is None:
            raise SetpointRefused(
                "no set-point yet to move from: central has no fused depth (and no "
                "--ref-mm / central.ref_mm)",
                limit="unknown",
                value_mm=math.nan if ref_mm is None else float(ref_mm),
            )
        # (by_mm is not None here: exactly one was given)
        target = float(ref_mm) if ref_mm is not None else current + float(by_mm or 0.0)
        if self.limits is not None:
            self.limits.check(target, current_mm=current)
        elif not math.isfinite(target):
            raise SetpointRefused(
                f"set-point: expected a finite depth, found {target!r}",
                limit="finite",
                value_mm=target,
            )
        self._override = target
        return target

    def resume(self, setpoint_mm: float) -> float:
        """Resume a saved set-point (a restarted central): it is the set-point from now on,
        the script is not replayed, nothing is latched to the first fused depth. Raises
        :class:`SetpointRefused` when it is outside the range (the step limit does not apply:
        the move was allowed when it was made)."""
        v = float(setpoint_mm)
        if self.limits is not None:
            self.limits.check(v, what="saved set-point")
        elif not (math.isfinite(v) and 0 < v < 10_000):
            raise SetpointRefused(
                f"saved set-point: expected 0 < ref < 10000 mm, found {v!r}",
                limit="range",
                value_mm=v,
            )
        self.base_mm = self._override = v
        self.script = RefScript()
        return v

    def _current(self, t: float) -> float | None:
        """The set-point in force at ``t`` without starting the reference (None: unknown)."""
        if self._override is not None:
            return self._override
        if self.base_mm is None:
            return None
        since = 0.0 if self.t0 is None else t - self.t0
        return self.base_mm + self.script.offset_mm(since)

    def _check_script_at_base(self) -> None:
        if self.limits is None or not self.script.steps:
            return
        try:
            check_script(self.script, self.limits, base_mm=self.base_mm)
        except SetpointRefused as exc:
            self.script_refusal = exc
            self.script = RefScript()

    @property
    def current_mm(self) -> float:
        """The initial reference, or 0.0 while still unknown."""
        return 0.0 if self.base_mm is None else float(self.base_mm)
