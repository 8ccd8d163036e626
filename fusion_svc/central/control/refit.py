"""Refit: each set-point move is also a measurement of the plant's gain against the model's.

``lqi``'s feed-forward moves the head by the model's DC gain, and its integrator corrects the
rest at a speed the fused depth's noise limits (``docs/decisions.md`` §4b): on a plant whose
gain is a third of the model's, 3 mm of a 10 mm raise were still missing 30 s later. But the
move itself tells the gain. While a move runs, :class:`RefitController` records the fused
depth and its own commands; ``window_s`` after the move began it fits (pure: the tick count
is the clock)::

    y(k) − ȳ_pre  ≈  ρ · ŷ(k − d),     k over the window, d = 0 … max_lag periods

    ȳ_pre   the mean fused depth over the ``pre_s`` before the move (the head at rest)
    ŷ       the model's response, from rest, to the commands sent minus their mean over the
            pre window (the model in charge: its C already scaled by the ρ adopted so far)
    ρ, d    least squares: ρ_d = ⟨ŷ_d, y⟩ / ⟨ŷ_d, ŷ_d⟩, the d with the smallest residual
            (d absorbs the fused depth's lag and the command's period of delay)

A move is recorded only when it starts from rest: the reference still for ``pre_s`` before
it, no plan running and no hold in that time, and the fused depth then within ``rest_mm`` of
the reference and not drifting (:func:`at_rest`; else the model's response from rest is not
what the plant does: a head still recovering from a hold passes for a plant of another gain). The
same fit is made with the model's time constants scaled by each of ``speeds``. ρ is
adopted (:func:`judge_fit`, in this order) only if the model expected a move of at least
``min_move_mm``; ρ > 0 (a wrong sign is the sign check's business: ``commissioning.py``); the
fit explains the move (residual ≤ ``max_resid_frac`` of the fitted move); no other speed fits
clearly better (residual < ``speed_ratio`` × this one: then the model's *speed* is wrong, and a
gain fitted to it would be wrong too: on a plant twice as slow the fit says about 0.5, and
adopting it makes that loop unstable; see *the speed* below); ρ is *clearly* not 1, outside
``[1/band, band]`` (on the controller's own model the fit scatters by about ±20 %: the
cameras' slow errors); and the product of the ρ's stays within ``rho_min`` … ``rho_max``. A
window with a missing depth is not fitted. Then:

- the controller is designed again on the model with ``C`` scaled by the product of the ρ's
  (as the sign check's ``adapt`` does: the same transfer function as scaling ``B``, where
  python-control's Riccati solver fails for some ρ), and takes the move on from the plant's
  state by the fitted model (the steady state before the move driven by the commands since):
  its estimate *and its reference model* start there, the rest of the move is planned from
  that depth and its rate, and its integrator starts at what the plant needed at rest beyond
  the fitted model (a leak, a weight), not where the command does not jump (the old
  integrator held the old model's error, and unwinding it through the slow integral action
  swung the head long after the takeover; ``docs/decisions.md`` §4f). A model no
  controller can be designed for (a ValueError from the design) is not adopted, and the
  controller in charge stays. Its price of current is the weights' × the square of
  ``ρ / max(1, f)`` (``build.lqi_design``; ``f`` the adopted speed, 1 for a gain alone): for
  a gain alone the adopted model's own loop (the nominal closed loop); on a slower plant,
  taking over a move that swings, a faster loop (*interim*), until the next move from rest,
  which switches (bumplessly) to the price × ρ², the adopted model's own loop
  (``docs/decisions.md`` §4e, §4f);
- the rest of the move is planned again, from the fitted model's depth and rate now to the
  set-point,
  along the limits :meth:`RefitController.limits` gives (a weaker plant needs more current
  for the same speed, and the feed-forward must stay within the valves); the beam is held
  until that plan has arrived (``beam_hold_reason``).

**The speed** (``fit_speed``, ``central.lqi_refit_speed``). When another speed fits clearly
better *and* the model's own speed does not explain the move (its residual above
``speed_resid_frac`` of the fitted move: a slightly better fit of a move the model explains
is the cameras' noise), that model is adopted if it explains the move itself
(:func:`judge_speed`: the same rules for it, the product of the speeds within
``speed_min`` … ``speed_max``), with its fitted gain where that is outside the band; the
controller is designed on it and the move re-planned as above. A model slower by ``f`` can
follow only a trajectory slowed in time by ``f`` with the same currents: the limits are the
reference's rate × ``min(1, ρ)/max(1, f)`` and its acceleration × ``min(1, ρ)/max(1, f)²``
(a faster model keeps the reference's), and while they are below the reference's own, every
later move of the reference is followed
along them (a plan from where the reference was; the beam held while it runs, and the move
recorded and refitted as any other). A 10 s window tells a speed from a gain only roughly (a
plant twice as slow was fitted as 2–2.8× slower, with gains 1–1.6).

Every move refits (the ρ's and the speeds multiply), so a later move refines an earlier one's
estimate.

**The head's own shift** (``shift_mm`` > 0; off by default, ``central.lqi_shift_mm``): the
integrator corrects a patient's own move of the head on the bladder as slowly as any offset.
With the set-point and any plan at rest for ``shift_steady_s``, a fused depth more than
``shift_mm`` from the set-point on one side for ``shift_confirm_s``, after having been within a
third of that less than ``shift_rise_s`` before (sudden: a drift or a plant's own swing is the
integrator's to correct), is taken, ``shift_wait_s`` later (the fused depth catching up), as the
head having moved by the mean error then: the bladder's target moves the other way by as much,
along a new plan (the beam held), and the controller sees the fused depth minus the shifts
taken, so its model stays the bladder's. Not while the last move's fit found a model that does
not explain it (its own error would pass for a shift). How often it is right, and what a wrong
one costs, is in ``docs/decisions.md`` §4e; that is why it is off.

The adopted ρ and speed are saved with central's state (``central/state_file.py``, with the
model's fingerprint): a central restarted within the state's age resumes them
(:meth:`initial_state`'s ``model_gain``, ``model_speed``: the adopted model's own loop), so the
next move is not made on the model as it was; a central started afresh, on another model, or
under a commissioning check (which runs again first), starts from the model and refits on the
next move. The head's own shifts are not saved. Figures: ``docs/results/control.md``;
the choice of the settings: ``docs/decisions.md`` §4e.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ...config_base import check_numbers
from ...errors import ConfigError
from ...model import LinearModel, output_mm, slowed
from .lqi import LQIController
from .trajectory import REPLAN_HOLD_TICKS, Trajectory, TrajectoryState

__all__ = [
    "RefitSettings",
    "GainFit",
    "fit_gain",
    "judge_fit",
    "RefitState",
    "RefitOutput",
    "RefitController",
]


@dataclass(frozen=True, slots=True)
class RefitSettings:
    """``ts`` (s, the tick); ``pre_s`` (s, the baseline before a move); ``window_s`` (s, how long
    a move is recorded from its start); ``band`` (> 1: ρ is adopted outside ``[1/band,
    band]``); ``min_move_mm`` (mm, the model's expected move needed for a fit);
    ``max_lag_s`` (s, the largest lag fitted); ``rho_min``, ``rho_max``: the range of the
    product of the adopted ρ's (beyond it: not adopted); ``rest_mm`` (mm, how near the
    reference and how still the head must be before a move, :func:`at_rest`); ``speeds``
    (the factors of the model's time constants also fitted) and ``speed_ratio`` (another
    speed's residual below this share of the model's: its speed is wrong);
    ``max_resid_frac`` (the residual allowed, a share of the fitted move); ``fit_speed``
    (whether a speed that fits clearly better is adopted, else the fit is only kept out),
    ``speed_resid_frac`` (a speed is adopted only when the model's own residual is above
    this share of its fitted move) and ``speed_min``, ``speed_max`` (the range of the
    product of the adopted speeds); ``shift_mm`` (mm,
    > 0: the head's own shift is taken, 0: off) and its ``shift_confirm_s``,
    ``shift_rise_s``, ``shift_steady_s``, ``shift_wait_s`` (s; the module docstring)."""

    ts: float
    pre_s: float = 2.0
    window_s: float = 10.0
    band: float = 1.5
    min_move_mm: float = 3.0
    max_lag_s: float = 0.6
    rho_min: float = 0.1
    rho_max: float = 10.0
    rest_mm: float = 1.0
    speeds: tuple[float, ...] = (0.5, 0.7, 1.4, 2.0, 2.8)
    speed_ratio: float = 0.8
    max_resid_frac: float = 0.2
    fit_speed: bool = True
    speed_resid_frac: float = 0.1
    speed_min: float = 0.25
    speed_max: float = 4.0
    shift_mm: float = 0.0
    shift_confirm_s: float = 0.25
    shift_rise_s: float = 0.5
    shift_steady_s: float = 2.0
    shift_wait_s: float = 0.5

    def __post_init__(self) -> None:
        check_numbers(
            self,
            "refit",
            positive=(
                "ts",
                "pre_s",
                "window_s",
                "min_move_mm",
                "max_lag_s",
                "rho_min",
                "rest_mm",
                "speed_ratio",
                "max_resid_frac",
                "speed_resid_frac",
                "shift_confirm_s",
                "shift_rise_s",
            ),
            nonnegative=("shift_mm", "shift_steady_s", "shift_wait_s"),
        )
        if not (math.isfinite(self.band) and self.band > 1):
            raise ConfigError(f"refit: band expected a number > 1, found {self.band!r}")
        if not (math.isfinite(self.rho_max) and self.rho_max > self.rho_min):
            raise ConfigError(f"refit: rho_max expected > rho_min, found {self.rho_max!r}")
        if not (math.isfinite(self.speed_min) and 0 < self.speed_min < 1 < self.speed_max):
            raise ConfigError(
                f"refit: speed_min, speed_max expected 0 < speed_min < 1 < speed_max, found "
                f"{self.speed_min!r}, {self.speed_max!r}"
            )

    @property
    def n_pre(self) -> int:
        return max(2, int(round(self.pre_s / self.ts)))

    @property
    def n_win(self) -> int:
        return max(4, int(round(self.window_s / self.ts)))

    @property
    def max_lag(self) -> int:
        return int(round(self.max_lag_s / self.ts))

    @property
    def n_confirm(self) -> int:
        return max(2, int(round(self.shift_confirm_s / self.ts)))

    @property
    def n_rise(self) -> int:
        return max(1, int(round(self.shift_rise_s / self.ts)))

    @property
    def n_wait(self) -> int:
        return int(round(self.shift_wait_s / self.ts))

    @property
    def n_steady(self) -> int:
        return int(round(self.shift_steady_s / self.ts))


@dataclass(frozen=True, slots=True)
class GainFit:
    """rho : the fitted gain over the model's; lag : periods; resid_mm : rms residual of the
    fit, mm; resid_model_mm : the same with ρ = 1 (the model as it is), mm; move_model_mm :
    the model's response at the window's end, mm."""

    rho: float
    lag: int
    resid_mm: float
    resid_model_mm: float
    move_model_mm: float
    #: the speed factor of the alternative that fitted best (1: the model's own speed), its
    #: residual (mm), its fitted gain and its response at the window's end (mm)
    speed: float = 1.0
    resid_speed_mm: float = math.nan
    rho_speed: float = math.nan
    move_speed_mm: float = math.nan


def _best_gain(y: np.ndarray, yh: np.ndarray, max_lag: int) -> tuple[float, int, float] | None:
    """(ρ, lag, rms residual) of the least-squares fit ``y ≈ ρ ŷ(k − d)`` over the lags."""
    best: tuple[float, int, float] | None = None
    for d in range(0, max(0, max_lag) + 1):
        yd = np.concatenate([np.zeros(d), yh[: yh.size - d]])
        den = float(yd @ yd)
        if den <= 0.0:
            continue
        rho = float(yd @ y) / den
        r = float(np.sqrt(np.mean((y - rho * yd) ** 2)))
        if best is None or r < best[2]:
            best = (rho, d, r)
    return best


def fit_gain(
    model: LinearModel,
    y_pre_mm: np.ndarray,
    u_pre_mA: np.ndarray,
    y_mm: np.ndarray,
    u_mA: np.ndarray,
    *,
    max_lag: int,
    alternatives: Sequence[tuple[float, LinearModel]] = (),
) -> GainFit:
    """The fit of the module docstring: ``y_pre_mm``, ``u_pre_mA`` the fused depths and commands
    before the move, ``y_mm``, ``u_mA`` over the window (mm, mA, one a period).
    ``alternatives``: ``(speed factor, model)`` pairs fitted the same way; the best of them
    is reported (``speed``, ``resid_speed_mm``), the gain is the model's own."""
    y = np.asarray(y_mm, dtype=float) - float(np.mean(y_pre_mm))
    du = np.asarray(u_mA, dtype=float) - float(np.mean(u_pre_mA))
    yh = output_mm(model, du)
    best = _best_gain(y, yh, max_lag)
    if best is None:  # the model expected no move at all
        return GainFit(math.nan, 0, math.nan, float(np.sqrt(np.mean(y**2))), 0.0)
    rho, d, r = best
    yd = np.concatenate([np.zeros(d), yh[: yh.size - d]])
    speed, r_speed, rho_speed, move_speed = 1.0, r, rho, float(yh[-1])
    for factor, alt in alternatives:
        yh_alt = output_mm(alt, du)
        b = _best_gain(y, yh_alt, max_lag)
        if b is not None and b[2] < r_speed:
            speed, r_speed, rho_speed, move_speed = float(factor), b[2], b[0], float(yh_alt[-1])
    resid_model = float(np.sqrt(np.mean((y - yd) ** 2)))
    return GainFit(
        rho, d, r, resid_model, float(yh[-1]), speed, r_speed, float(rho_speed), move_speed
    )


def at_rest(pre: Sequence[tuple[float, float]], ref_mm: float | None, s: RefitSettings) -> bool:
    """Whether the head was at rest at the reference over the pre window ``pre`` ((y, u) mm,
    mA, one a tick): its mean within ``rest_mm`` of ``ref_mm`` and its two halves' means
    within ``rest_mm`` of each other (not still recovering from a hold or a start; the fused
    depth's own slow errors at rest move a half's mean by up to about half a millimetre)."""
    y = np.asarray([v for v, _ in pre], dtype=float)
    if ref_mm is None or y.size < 4 or not np.all(np.isfinite(y)):
        return False
    half = y.size // 2
    return bool(
        abs(float(np.mean(y)) - ref_mm) <= s.rest_mm
        and abs(float(np.mean(y[half:]) - np.mean(y[:half]))) <= s.rest_mm
    )


def explains(fit: GainFit, s: RefitSettings) -> bool:
    """Whether the model, with its gain fitted, explains the move: a positive gain, the
    residual within ``max_resid_frac`` of the move, no other speed clearly better."""
    move = abs(fit.rho * fit.move_model_mm)
    return bool(
        math.isfinite(fit.rho)
        and fit.rho > 0
        and fit.resid_mm <= s.max_resid_frac * move
        and not fit.resid_speed_mm < s.speed_ratio * fit.resid_mm
    )


def _move_rules(
    subject: str, rho: float, move_model_mm: float, resid_mm: float, s: RefitSettings
) -> str:
    """The rules every adopted model's fit meets, or why not: it expected a move of at least
    ``min_move_mm``, its fitted gain is positive, its residual within ``max_resid_frac`` of
    the fitted move."""
    move = abs(rho * move_model_mm)
    if not (abs(move_model_mm) >= s.min_move_mm):
        return f"{subject} expected a move of {move_model_mm:.1f} mm, < {s.min_move_mm:g}"
    if not (math.isfinite(rho) and rho > 0):
        return f"{subject}'s gain is not positive (a wrong sign is the sign check's business)"
    if not resid_mm <= s.max_resid_frac * move:
        return (
            f"{subject} leaves {resid_mm:.2f} mm of a {move:.1f} mm move unexplained (more "
            f"than {s.max_resid_frac:.0%})"
        )
    return ""


def judge_fit(fit: GainFit, rho_now: float, s: RefitSettings) -> str:
    """Why ``fit`` is not adopted, or '' when it is (the rules of the module docstring, in
    order); ``rho_now``: the product of the ρ's adopted before."""
    why = _move_rules("the model", fit.rho, fit.move_model_mm, fit.resid_mm, s)
    if why:
        return why
    if fit.resid_speed_mm < s.speed_ratio * fit.resid_mm:
        return (
            f"the model's speed is wrong, not its gain: {fit.speed:g}× its time constants fit "
            f"with {fit.resid_speed_mm:.2f} mm"
        )
    if 1.0 / s.band <= fit.rho <= s.band:
        return f"within 1/{s.band:g}..{s.band:g} of the model"
    if not (s.rho_min <= rho_now * fit.rho <= s.rho_max):
        return f"the gain ×{rho_now * fit.rho:.2f} outside {s.rho_min:g}..{s.rho_max:g}"
    return ""


def speed_wrong(fit: GainFit, s: RefitSettings) -> bool:
    """Whether another speed of the model fits the move clearly better than its own."""
    return bool(fit.resid_speed_mm < s.speed_ratio * fit.resid_mm)


def judge_speed(fit: GainFit, rho_now: float, speed_now: float, s: RefitSettings) -> str:
    """Why the speed that fitted better (``fit.speed``, with its gain ``fit.rho_speed``) is
    not adopted, or '' when it is: the model's own speed must not explain the move (its
    residual above ``speed_resid_frac`` of it: a better fit of a move the model explains
    within the cameras' errors is no sign of another speed),
    the same rules as :func:`judge_fit`'s for that model (the move it expected, a positive
    gain, the residual), and the products of the speeds and of
    the gains within their ranges; its gain is adopted with it only outside the band."""
    own = abs(fit.rho * fit.move_model_mm)
    if fit.resid_mm <= s.speed_resid_frac * own:
        return (
            f"the model's own speed explains the move too ({fit.resid_mm:.2f} mm of "
            f"{own:.1f} mm): not clear enough to change its speed"
        )
    why = _move_rules("that model", fit.rho_speed, fit.move_speed_mm, fit.resid_speed_mm, s)
    if why:
        return why
    if not (s.speed_min <= speed_now * fit.speed <= s.speed_max):
        return f"the speed ×{speed_now * fit.speed:.2f} outside {s.speed_min:g}..{s.speed_max:g}"
    rho = rho_now * (1.0 if 1.0 / s.band <= fit.rho_speed <= s.band else fit.rho_speed)
    if not (s.rho_min <= rho <= s.rho_max):
        return f"the gain ×{rho:.2f} outside {s.rho_min:g}..{s.rho_max:g}"
    return ""


@dataclass(frozen=True, slots=True)
class RefitState:
    """controller, inner : the controller in charge and its state; rho : the product of the ρ's
    adopted; pre : the last ``n_pre`` (y, u) before a move (kept as it was while a move is
    recorded); win : the (y, u) recorded since a move began (None: none); r_last : the
    reference of the last tick; plan : the re-planned rest of a move or the correction of a
    shift (None: none); fits : how many fits were made; u_last : the last command, mA;
    offset_mm : the head's own shift on the bladder taken so far, mm (the controller sees the
    fused depth minus it); trusted : whether the last fit's model explained its move (shifts
    are taken only then); steady, errs, waited : the shift test's ticks at rest, its recent
    errors (mm) and the ticks waited since it saw a departure (−1: none); shifts : how many
    shifts were taken; still : ticks since the reference last moved or a plan last ran;
    speed : the product of the speed factors adopted (the model's time constants × it);
    interim : whether the controller in charge is the one that took over a move (on a
    slower plant: a faster loop than the adopted model's own), not yet the one
    for that model's later moves; the next move from rest switches."""

    controller: Any = field(default=None, repr=False)
    inner: Any = None
    rho: float = 1.0
    speed: float = 1.0
    interim: bool = False
    pre: tuple[tuple[float, float], ...] = ()
    win: tuple[tuple[float, float], ...] | None = None
    r_last: float | None = None
    plan: TrajectoryState | None = None
    fits: int = 0
    u_last: float | None = None
    offset_mm: float = 0.0
    trusted: bool = True
    waited: int = -1
    still: int = 0
    steady: int = 0
    errs: tuple[float, ...] = ()
    shifts: int = 0


@dataclass(frozen=True, slots=True)
class RefitOutput:
    """u_mA : the command, mA; state : the next :class:`RefitState`."""

    u_mA: float
    state: RefitState


class RefitController:
    """A :class:`~.base.Controller` that refits the model's gain and speed on every move
    (module docstring).

    Parameters
    ----------
    model : the model the controller is first designed on
    design : builds the controller for a model and a scale of the price of current (its
        square multiplies the configured ``r_u``: ``build.lqi_design``)
    trajectory : the reference's trajectory (its limits, scaled by :meth:`limits`, re-plan a
        move and follow later ones on a weaker or slower plant)
    settings : :class:`RefitSettings`
    report : called with the line of a fit adopted (central logs it as a warning)
    note : called with the line of a fit kept out, or of a move not fitted (default:
        ``report``; central logs it as information)
    """

    def __init__(
        self,
        model: LinearModel,
        design: Callable[[LinearModel, float], LQIController],
        *,
        trajectory: Trajectory,
        settings: RefitSettings,
        report: Callable[[str], None] | None = None,
        note: Callable[[str], None] | None = None,
    ) -> None:
        self.model, self.design, self.trajectory, self.s = model, design, trajectory, settings
        self.nominal = design(model, 1.0)
        # the model at the other speeds, made now: their first making imports scipy's matrix
        # logarithm, which takes most of a second, too long for a tick (the fit itself, ~5 ms)
        self._speeds: dict[float, LinearModel] = {1.0: model}
        self._limits: dict[tuple[float, float], Trajectory] = {}
        # made now (kept by _at_speed; a later speed's are made from the same import, ms)
        self.alternatives = tuple((f, self._at_speed(f)) for f in settings.speeds)
        self.report = report or (lambda line: None)
        self.note = note or self.report

    def _at_speed(self, speed: float) -> LinearModel:
        """The model with its time constants × ``speed`` (kept: a tick only looks it up)."""
        if speed not in self._speeds:
            self._speeds[speed] = slowed(self.model, speed)
        return self._speeds[speed]

    def _model(self, rho: float, speed: float = 1.0) -> LinearModel:
        return self._scaled(self._at_speed(speed), rho)

    def _alternatives(self, st: RefitState) -> list[tuple[float, LinearModel]]:
        """The other speeds, relative to the model in charge (its speed and gain)."""
        return [(f, self._model(st.rho, st.speed * f)) for f in self.s.speeds]

    def limits(self, st: RefitState) -> Trajectory:
        """The trajectory the model in charge can follow within the valves: the reference's
        rate × ``min(1, ρ) / max(1, speed)``, its acceleration × ``min(1, ρ) / max(1,
        speed)²`` (a weaker plant needs more current for the same move; a slower one the same
        current for a move slowed in time by its factor)."""
        k = min(1.0, st.rho)
        f = max(1.0, st.speed)
        if k == 1.0 and f == 1.0:
            return self.trajectory
        if (k, f) not in self._limits:  # kept: a tick only looks it up
            self._limits[(k, f)] = Trajectory(
                v_max_mm_s=self.trajectory.v_max * k / f,
                a_max_mm_s2=self.trajectory.a_max * k / (f * f),
            )
        return self._limits[(k, f)]

    @staticmethod
    def _scaled(model: LinearModel, rho: float) -> LinearModel:
        return model if rho == 1.0 else dataclasses.replace(model, C=model.C * rho)

    def model_id(self) -> str:
        """The model's :meth:`~fusion_svc.model.LinearModel.fingerprint`: an adopted gain is
        only valid against the model it was fitted on (the state file saves both)."""
        return self.model.fingerprint()

    def initial_state(
        self, *, u0_mA: float | None = None, model_gain: float = 1.0, model_speed: float = 1.0
    ) -> RefitState:
        """The state before any measurement, designed on the model with the gain
        ``model_gain`` and the speed ``model_speed`` already adopted (a restarted central
        resuming a refit: the state file); raises ValueError naming the range when one is
        outside ``rho_min`` … ``rho_max`` (``speed_min`` … ``speed_max``) or not a number."""
        if model_gain == 1.0 and model_speed == 1.0:
            return RefitState(self.nominal, self.nominal.initial_state(u0_mA=u0_mA))
        s = self.s
        if not (math.isfinite(model_gain) and s.rho_min <= model_gain <= s.rho_max):
            raise ValueError(
                f"a model gain of {model_gain!r}, outside {s.rho_min:g}..{s.rho_max:g}"
            )
        if not (math.isfinite(model_speed) and s.speed_min <= model_speed <= s.speed_max):
            raise ValueError(
                f"a model speed of {model_speed!r}, outside {s.speed_min:g}..{s.speed_max:g}"
            )
        ctrl = self.design(self._model(model_gain, model_speed), model_gain)
        return RefitState(
            ctrl,
            ctrl.initial_state(u0_mA=u0_mA),
            rho=float(model_gain),
            speed=float(model_speed),
        )

    def step(self, state: RefitState, y_mm: float | None, ref_mm: float) -> RefitOutput:
        """The controller in charge's step (toward the re-planned reference while there is
        one), the move's record and its fit, the head's own shift."""
        s = self.s
        plan = state.plan
        target = ref_mm - state.offset_mm  # where the bladder puts the head at the set-point
        r = target
        moved = state.r_last is not None and ref_mm != state.r_last
        if moved and state.interim and self._from_rest(state):
            state = self._settled_design(state)
        traj = self.limits(state)
        follow = moved and plan is None and self._slower(state)
        if follow:
            # the reference moves faster than the model in charge can follow: it is followed
            # along that model's limits, from where it was (a move like any other: recorded)
            plan = TrajectoryState(state.r_last - state.offset_mm)
        if plan is not None:
            plan = traj.step(plan, target, s.ts)
            r = plan.r_mm
            if traj.settled(plan, target):
                plan = None
        y_in = None if y_mm is None else float(y_mm) - state.offset_mm
        out = state.controller.step(state.inner, y_in, r)
        st = dataclasses.replace(state, inner=out.state, plan=plan, u_last=out.u_mA)
        sample = (math.nan if y_in is None else y_in, float(out.u_mA))
        still = 0 if moved or plan is not None else state.still + 1  # a plan moves the bladder
        st = dataclasses.replace(st, r_last=ref_mm, still=still)
        if st.win is None:
            # a move from rest begins (the reference still over the pre window, no plan
            # running): record it
            if moved and (plan is None or follow) and self._from_rest(state):
                nxt = dataclasses.replace(st, win=(sample,), steady=0, errs=(), waited=-1)
                return RefitOutput(out.u_mA, nxt)
            st = dataclasses.replace(st, pre=(st.pre + (sample,))[-s.n_pre :])
            return RefitOutput(out.u_mA, self._shift(st, y_in, ref_mm, moved))
        win = st.win + (sample,)
        if len(win) < s.n_win:
            return RefitOutput(out.u_mA, dataclasses.replace(st, win=win))
        pre = st.pre  # the move's baseline: not updated while it was recorded
        st = dataclasses.replace(
            st, win=None, pre=win[-s.n_pre :], fits=st.fits + 1, steady=0, errs=(), waited=-1
        )
        return RefitOutput(out.u_mA, self._refit(st, pre, win, y_in))

    def _from_rest(self, state: RefitState) -> bool:
        """Whether a move beginning now starts from rest: no move being recorded or planned,
        the reference still for ``pre_s`` and the fused depth at it (:func:`at_rest`)."""
        s = self.s
        return (
            state.win is None
            and state.plan is None
            and len(state.pre) >= s.n_pre
            and state.still >= s.n_pre
            and state.r_last is not None
            and at_rest(state.pre, state.r_last - state.offset_mm, s)
        )

    def _slower(self, state: RefitState) -> bool:
        """Whether the adopted model follows only a slower trajectory than the reference's
        (:meth:`limits`: a weaker or a slower plant)."""
        return state.rho < 1.0 or state.speed > 1.0

    def _design(self, rho: float, speed: float, scale: float) -> LQIController | None:
        """The controller for the model of gain ``rho`` and speed ``speed`` (price of current
        × ``scale``²), or None, noted, where its design fails (a Riccati solver that does not
        converge, a model the LQI refuses: a ValueError): the controller in charge then stays,
        and the tick goes on (before ``lqg.py``'s unused LQR gain was left out, the model at
        0.7× its time constants raised here, and central's loop with it)."""
        try:
            return self.design(self._model(rho, speed), scale)
        except ValueError as exc:
            self.note(
                f"refit: no controller could be designed for a plant of gain ×{rho:.2f}, speed "
                f"×{speed:g} ({exc}); the controller in charge stays"
            )
            return None

    def _settled_design(self, st: RefitState) -> RefitState:
        """The first move from rest after an interim takeover (on a slower plant): the
        controller for the adopted model's later moves, the price of current scaled by ρ²
        (the faster loop follows the fused depth's errors more, decisions §4e), started
        bumplessly from the estimate and the last command (at rest: taken while the command
        still moved, the integrator would absorb the difference and move the head)."""
        ctrl = self._design(st.rho, st.speed, st.rho)
        if ctrl is None:  # the takeover's controller stays in charge
            return dataclasses.replace(st, interim=False)
        # the estimate carries over: every speed's model has the model's state variables
        # (:func:`~fusion_svc.model.slowed` scales its continuous-time A and B) and C × ρ
        x0 = getattr(st.inner, "x_pred", None)
        inner = ctrl.initial_state(u0_mA=st.u_last, x0=x0)
        self.note(f"refit: a new move; the controller for a plant of gain ×{st.rho:.2f}")
        return dataclasses.replace(st, controller=ctrl, inner=inner, interim=False)

    def _shift(self, st: RefitState, y_in: float | None, ref_mm: float, moved: bool) -> RefitState:
        """The head's own shift on the bladder (``shift_mm`` > 0; module docstring)."""
        s = self.s
        if s.shift_mm <= 0:
            return st
        if moved or st.plan is not None or y_in is None or not st.trusted:
            return dataclasses.replace(st, steady=0, errs=(), waited=-1)
        e = y_in + st.offset_mm - ref_mm  # the head's error against the set-point
        n, rise = s.n_confirm, s.n_rise
        errs = (st.errs + (e,))[-(n + rise) :]
        st = dataclasses.replace(st, steady=st.steady + 1, errs=errs)
        if st.steady < s.n_steady or len(errs) < n + rise:
            return st
        hist = np.asarray(errs)
        if st.waited < 0:  # not yet seen: a sudden departure from the set-point
            last, before = hist[-n:], hist[:rise]
            out_one_side = bool(np.all(last > s.shift_mm) or np.all(last < -s.shift_mm))
            if not (out_one_side and np.min(np.abs(before)) < s.shift_mm / 3):
                return st
        if st.waited < s.n_wait:  # seen: let the fused depth catch up with the head
            return dataclasses.replace(st, waited=st.waited + 1)
        shift = float(np.mean(hist[-n:]))
        if not abs(shift) > s.shift_mm:  # it did not last: no shift
            return dataclasses.replace(st, waited=-1)
        self.report(
            f"refit: the head moved by {shift:+.2f} mm on its own (at rest, within "
            f"{s.shift_rise_s + s.shift_confirm_s:g} s): the bladder's target moves by "
            f"{-shift:+.2f} mm"
        )
        return dataclasses.replace(
            st,
            offset_mm=st.offset_mm + shift,
            plan=TrajectoryState(ref_mm - st.offset_mm),
            steady=0,
            errs=(),
            waited=-1,
            shifts=st.shifts + 1,
        )

    def _refit(
        self,
        st: RefitState,
        pre_samples: tuple[tuple[float, float], ...],
        win: tuple[tuple[float, float], ...],
        y_mm: float | None,
    ) -> RefitState:
        s = self.s
        pre = np.asarray(pre_samples, dtype=float)
        w = np.asarray(win, dtype=float)
        if y_mm is None or not (np.all(np.isfinite(pre)) and np.all(np.isfinite(w))):
            self.note("refit: a depth was missing during the move; no fit")
            return st
        fit = fit_gain(
            self._model(st.rho, st.speed),
            pre[:, 0],
            pre[:, 1],
            w[:, 0],
            w[:, 1],
            max_lag=s.max_lag,
            alternatives=self._alternatives(st),
        )
        line = (
            f"refit: the head moved {fit.rho:.2f}× what the model (gain ×{st.rho:.2f}, speed "
            f"×{st.speed:g}) predicts (lag {fit.lag} periods, residual {fit.resid_mm:.2f} mm "
            f"against {fit.resid_model_mm:.2f} mm)"
        )
        rho, speed = st.rho * fit.rho, st.speed
        if s.fit_speed and speed_wrong(fit, s):
            # another speed explains the move clearly better: that model, with its own gain
            # (changed only when it is clearly not 1, as for the model's own speed)
            why = judge_speed(fit, st.rho, st.speed, s)
            speed = st.speed * fit.speed
            rho = st.rho * (1.0 if 1.0 / s.band <= fit.rho_speed <= s.band else fit.rho_speed)
            line += (
                f"; {fit.speed:g}× its time constants fit with {fit.resid_speed_mm:.2f} mm "
                f"at {fit.rho_speed:.2f}× its gain"
            )
            trusted = not why
        else:
            why = judge_fit(fit, st.rho, s)
            trusted = explains(fit, s)
        # a model that does not explain a move cannot tell the head's own move from its own
        # error: no shift is taken while that holds (until a later move's fit explains it)
        st = dataclasses.replace(st, trusted=trusted)
        if why:
            self.note(f"{line}: kept ({why})")
            return st
        # the price of current as for a plant of gain ρ / max(1, speed): for a gain alone the
        # adopted model's own loop; on a slower plant, taking over a move that swings, a
        # faster loop than that, until the next move (:meth:`_settled_design`; the choice:
        # decisions §4e, §4f)
        weight = rho / max(1.0, speed)
        ctrl = self._design(rho, speed, weight)
        if ctrl is None:
            self.note(f"{line}: not adopted (no controller for it)")
            return st
        self.report(f"{line}: adopted, gain ×{rho:.2f}, speed ×{speed:g}")
        # the plant's state now, by the fitted model: the steady state before the move driven
        # by the commands since (their deviation from the mean before it), in the new
        # controller's model (``base.A``, ``base.B``, ``base.target``); what the plant needed
        # at rest beyond that model (the mean command before the move less the model's
        # steady current there) is the integrator's to supply
        base = ctrl.base
        x, u_ss = base.target(float(np.mean(pre[:, 0])))
        bias = float(np.mean(pre[:, 1])) - base.u_offset_mA - u_ss
        for u in w[:, 1] - float(np.mean(pre[:, 1])):
            x = base.A @ x + base.B[:, 0] * (u_ss + float(u))
        d0 = float(base.y0_mm + 1000.0 * float((base.C @ x).item()))
        # its depth's rate now (the last command held), from which the re-planned rest of the
        # move starts: the feed-forward takes the fitted model on from its motion, with the
        # integrator at the bias (LQIController.initial_state's takeover)
        x_next = base.A @ x + base.B[:, 0] * (u_ss + float(w[-1, 1] - np.mean(pre[:, 1])))
        v0 = 1000.0 * float((base.C @ (x_next - x)).item()) / s.ts
        inner = ctrl.initial_state(u0_mA=st.u_last, x0=x, bias_mA=bias)
        return dataclasses.replace(
            st,
            controller=ctrl,
            inner=inner,
            rho=rho,
            speed=speed,
            plan=TrajectoryState(d0, v0),
            interim=weight != rho,
        )

    def hold(self, state: RefitState) -> RefitState:
        """A period with the valves closed: the controller's hold; a move's record is dropped,
        and the head is not at rest again until it has been for ``pre_s`` (the shift test
        starts afresh). A takeover's plan not yet started (:meth:`_refit`), and after a hold
        of :data:`~.trajectory.REPLAN_HOLD_TICKS` any plan under way (a takeover's or a
        followed move), starts again, at rest, where the hold left the plant by its model: the
        plant has moved on with the valves closed, off the plan (a plan left where it was, with
        the reference model at the plant's state, asked the feed-forward to close the drift in
        one period: the command at its limit, found in review; one from the plant's rate
        carried the sinking on through the trajectory's braking). A shorter hold lets a
        running plan wait where it was. Without a plan, the core plans its trajectory again
        (:class:`~..core.CentralCore`)."""
        was = state.inner  # an LQIState: the controllers the refit designs are LQIControllers
        inner = state.controller.hold(was)
        plan = state.plan
        x = inner.x_start if inner.x_pred is None else inner.x_pred
        not_started = was.x_pred is None and was.bias_mA is not None
        if plan is not None and x is not None and (not_started or inner.held >= REPLAN_HOLD_TICKS):
            b = state.controller.base
            plan = TrajectoryState(b.y0_mm + 1000.0 * float((b.C @ x).item()))
        return dataclasses.replace(
            state,
            inner=inner,
            plan=plan,
            win=None,
            pre=(),
            still=0,
            steady=0,
            errs=(),
            waited=-1,
            r_last=None,  # no move to follow from the reference before the hold
        )

    def beam_hold_reason(self, state: RefitState) -> str:
        if state.plan is not None:
            return (
                f"refit: a move planned on the fitted model (the gain ×{state.rho:.2f}, speed "
                f"×{state.speed:g}, the head's own shift {state.offset_mm:+.2f} mm)"
            )
        return state.controller.beam_hold_reason(state.inner)

    def describe(self) -> dict[str, Any]:
        d = self.nominal.describe()
        d["refit"] = {
            "band": self.s.band,
            "window_s": self.s.window_s,
            "pre_s": self.s.pre_s,
            "min_move_mm": self.s.min_move_mm,
            "fit_speed": self.s.fit_speed,
        }
        return d
