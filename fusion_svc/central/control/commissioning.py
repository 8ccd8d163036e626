"""Commissioning: a short excitation at start-up that checks the sign of the model's gain.

A controller designed on a model whose DC gain has the wrong sign drives the head the wrong
way, and its integrator makes it worse. The published model says more inlet current brings
the head closer to the camera (−0.42 mm/mA); the real testbed's recorded runs say the
opposite (``docs/testbed-model.md``). So before it hands over to the controller, a
:class:`CommissionedController` runs this test (pure: the tick count is the clock)::

    pre     hold u₀ (the current the valves apply at the start) for ``pre_s``: baseline
    bump    command u₀ − Δu (less inflation: the safe direction) for ``bump_s``
    Δy      = mean(y over the last third of the bump) − mean(y over the pre window), mm
    Δŷ      = the same difference of the model's own response to that input (from rest), mm
    σ       = std(y over the pre window) · √(1/n_pre + 1/n_end)   (white-noise approximation)

    verdict agree        sign(Δy) = sign(Δŷ) and |Δy| > z σ + floor
            contradict   sign(Δy) ≠ sign(Δŷ) and |Δy| > z σ + floor
            inconclusive otherwise

and then, by policy: ``agree`` → the controller designed on the model; ``contradict`` →
``refuse`` (keep commanding u₀, the head where the operator left it, and report it) or
``adapt`` (redesign on the model with its gain scaled by ``ρ = Δy/(g·(−Δu))``, ``g`` the model's
DC gain: the measured sign and
an estimate of the gain, which the controller's integrator then corrects; the scaling is put
on ``C``, not ``B``: the same transfer function, and the LQR design on ``ρB`` fails for many
values of ``ρ`` in python-control's Riccati solver where the one on ``ρC`` does not);
``inconclusive`` → ``refuse`` (never guess the sign). A loss of every camera during the test
(a hold) restarts it.

The estimate of the gain's size is biased (the bump is shorter than the plant's settling), the
sign is what the test is for. The white-noise σ is optimistic for the fused depth (its errors
are correlated), hence ``z`` = 4 and the ``floor`` of 0.3 mm by default.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ...config_base import check_numbers
from ...errors import ConfigError
from ...model import LinearModel, output_mm
from .base import Controller

__all__ = [
    "POLICIES",
    "SignCheck",
    "Verdict",
    "judge",
    "model_response_mm",
    "CommissioningState",
    "CommissioningOutput",
    "CommissionedController",
]

#: what ``central.commissioning`` accepts besides ``off``
POLICIES = ("refuse", "adapt")


@dataclass(frozen=True, slots=True)
class SignCheck:
    """The test's settings: ``pre_s``, ``bump_s`` (s), ``bump_mA`` (> 0, mA, applied
    downwards), ``z`` (standard deviations), ``floor_mm`` (mm), ``ts`` (s, the tick)."""

    ts: float
    pre_s: float = 2.0
    bump_s: float = 10.0
    bump_mA: float = 30.0
    z: float = 4.0
    floor_mm: float = 0.3

    def __post_init__(self) -> None:
        check_numbers(self, "commissioning", positive=("ts", "pre_s", "bump_s", "bump_mA", "z"))
        if not (math.isfinite(self.floor_mm) and self.floor_mm >= 0):
            raise ConfigError(f"commissioning: floor_mm expected >= 0 mm, found {self.floor_mm!r}")

    @property
    def n_pre(self) -> int:
        return max(2, int(round(self.pre_s / self.ts)))

    @property
    def n_bump(self) -> int:
        return max(3, int(round(self.bump_s / self.ts)))


@dataclass(frozen=True, slots=True)
class Verdict:
    """``kind``: ``agree`` | ``contradict`` | ``inconclusive``; ``dy_mm`` measured, ``dy_model_mm``
    the model's, ``sigma_mm`` the difference's standard deviation; ``ratio`` = Δy/Δŷ."""

    kind: str
    dy_mm: float
    dy_model_mm: float
    sigma_mm: float
    #: the model's steady-state response to the bump, mm (``g · (−Δu)``)
    dy_dc_mm: float = math.nan

    @property
    def ratio(self) -> float:
        """ρ = Δy / (g · (−Δu)): the plant's gain over the model's, from the measured response
        and the model's *steady-state* one (the plant has not settled by the end of the bump,
        so |ρ| is an underestimate; the model's own transient, an oscillating one for the
        published model, would bias it more)."""
        ref = self.dy_dc_mm if math.isfinite(self.dy_dc_mm) else self.dy_model_mm
        return self.dy_mm / ref if ref else math.nan

    def describe(self) -> str:
        return (
            f"commissioning: the head moved {self.dy_mm:+.2f} mm (σ {self.sigma_mm:.2f} mm) "
            f"where the model predicts {self.dy_model_mm:+.2f} mm: {self.kind}"
        )


def model_response_mm(model: LinearModel, check: SignCheck) -> float:
    """Δŷ (mm): the model's response to the bump, from rest, as the test measures it."""
    u = np.zeros(check.n_pre + check.n_bump)
    u[check.n_pre :] = -check.bump_mA
    ys_a = output_mm(model, u)
    end = ys_a[check.n_pre + 2 * check.n_bump // 3 :]
    return float(end.mean() - ys_a[: check.n_pre].mean())


def judge(
    y_mm: np.ndarray, dy_model_mm: float, check: SignCheck, *, dy_dc_mm: float = math.nan
) -> Verdict:
    """The verdict of the module docstring from the depths of the whole test (mm, one a tick,
    ``n_pre + n_bump`` of them)."""
    y = np.asarray(y_mm, dtype=float)
    if y.size != check.n_pre + check.n_bump:
        raise ValueError(f"y_mm: expected {check.n_pre + check.n_bump} samples, found {y.size}")
    pre = y[: check.n_pre]
    end = y[check.n_pre + 2 * check.n_bump // 3 :]
    dy = float(end.mean() - pre.mean())
    sigma = float(pre.std(ddof=1)) * math.sqrt(1.0 / pre.size + 1.0 / end.size)
    if abs(dy) <= check.z * sigma + check.floor_mm or dy_model_mm == 0.0:
        kind = "inconclusive"
    elif math.copysign(1.0, dy) == math.copysign(1.0, dy_model_mm):
        kind = "agree"
    else:
        kind = "contradict"
    return Verdict(kind, dy, float(dy_model_mm), sigma, float(dy_dc_mm))


@dataclass(frozen=True, slots=True)
class CommissioningState:
    """phase : ``test`` | ``run`` | ``refused``; u0_mA : the start current; y : the depths
    so far (test); controller, inner : the controller in charge and its state (run);
    verdict : the test's, once made."""

    phase: str = "test"
    u0_mA: float | None = None
    y: tuple[float, ...] = ()
    controller: Any = field(default=None, repr=False)
    inner: Any = None
    verdict: Verdict | None = None


@dataclass(frozen=True, slots=True)
class CommissioningOutput:
    """u_mA : the command, mA; state : the next :class:`CommissioningState`."""

    u_mA: float
    state: CommissioningState


class CommissionedController:
    """A :class:`~.base.Controller` that runs the sign check first (module docstring).

    Parameters
    ----------
    model : the model the controller is designed on
    design : builds the controller for a model (called with ``model``, or with ``model``'s
        ``C`` scaled by the measured ratio under ``adapt``)
    check : the test's settings
    policy : ``refuse`` or ``adapt`` (:data:`POLICIES`)
    u_rest_mA : the start current when the core gives none, mA
    report : called once with the verdict's line (central logs it)
    """

    def __init__(
        self,
        model: LinearModel,
        design: Callable[[LinearModel], Controller],
        *,
        check: SignCheck,
        policy: str = "refuse",
        u_rest_mA: float,
        report: Callable[[str], None] | None = None,
    ) -> None:
        if policy not in POLICIES:
            raise ConfigError(
                f"central.commissioning: expected off or one of {', '.join(POLICIES)}, "
                f"found {policy!r}"
            )
        self.model, self.design, self.check, self.policy = model, design, check, policy
        self.u_rest_mA = float(u_rest_mA)
        self.dy_model_mm = model_response_mm(model, check)
        self.nominal = design(model)
        self.report = report or (lambda line: None)

    def initial_state(self, *, u0_mA: float | None = None) -> CommissioningState:
        return CommissioningState(u0_mA=self.u_rest_mA if u0_mA is None else float(u0_mA))

    def _command(self, k: int, u0: float) -> float:
        return u0 - self.check.bump_mA if k >= self.check.n_pre else u0

    def step(
        self, state: CommissioningState, y_mm: float | None, ref_mm: float
    ) -> CommissioningOutput:
        """The test's command until it is done, then the chosen controller's (bumpless)."""
        u0 = self.u_rest_mA if state.u0_mA is None else state.u0_mA
        if state.phase == "run":
            out = state.controller.step(state.inner, y_mm, ref_mm)
            return CommissioningOutput(out.u_mA, dataclasses.replace(state, inner=out.state))
        if state.phase == "refused":
            return CommissioningOutput(u0, state)
        if y_mm is None:  # a tick without a depth spoils the test: start again
            return CommissioningOutput(u0, CommissioningState(u0_mA=u0))
        y = state.y + (float(y_mm),)
        if len(y) < self.check.n_pre + self.check.n_bump:
            return CommissioningOutput(self._command(len(y), u0), dataclasses.replace(state, y=y))
        dc = -1000.0 * self.model.dc_gain_m_per_mA * self.check.bump_mA
        verdict = judge(np.asarray(y), self.dy_model_mm, self.check, dy_dc_mm=dc)
        self.report(verdict.describe())
        if verdict.kind == "agree" or (verdict.kind == "contradict" and self.policy == "adapt"):
            ctrl = self.nominal
            if verdict.kind == "contradict":
                ctrl = self.design(dataclasses.replace(self.model, C=self.model.C * verdict.ratio))
            inner = ctrl.initial_state(u0_mA=self._command(len(y) - 1, u0))
            out = ctrl.step(inner, y_mm, ref_mm)
            nxt = CommissioningState("run", u0, (), ctrl, out.state, verdict)
            return CommissioningOutput(out.u_mA, nxt)
        return CommissioningOutput(u0, CommissioningState("refused", u0, (), None, None, verdict))

    def hold(self, state: CommissioningState) -> CommissioningState:
        if state.phase == "run":
            return dataclasses.replace(state, inner=state.controller.hold(state.inner))
        if state.phase == "test":
            return CommissioningState(u0_mA=state.u0_mA)
        return state

    def beam_hold_reason(self, state: CommissioningState) -> str:
        """The beam is held while the sign check moves the head, and for good when it refused
        the model (the head stays at the start current, no controller tracks)."""
        if state.phase == "test":
            return "commissioning: the sign check is moving the head"
        if state.phase == "refused":
            why = state.verdict.describe() if state.verdict is not None else "no verdict"
            return f"commissioning refused the model ({why}): no controller tracks"
        return state.controller.beam_hold_reason(state.inner)

    def describe(self) -> dict[str, Any]:
        d = self.nominal.describe()
        d["commissioning"] = {
            "policy": self.policy,
            "bump_mA": self.check.bump_mA,
            "pre_s": self.check.pre_s,
            "bump_s": self.check.bump_s,
            "z": self.check.z,
            "floor_mm": self.check.floor_mm,
            "model_response_mm": self.dy_model_mm,
        }
        return d
