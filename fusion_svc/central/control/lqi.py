"""LQI: the LQG of :mod:`.lqg` with integral action on the tracking error, and anti-windup.

The published LQG tracks through its feed-forward ``u_ss(r)`` alone, so any error in the
model's DC gain, the inlet dead band, a leak or a patient's weight leaves a steady-state
offset. This controller adds the integral of the tracking error as a state and designs the
feedback on the augmented model (the same model, period and estimator as :mod:`.lqg`)::

    z(k+1) = z(k) + Ts (C x(k) − r(k))                        (m·s)
    [x; z](k+1) = [[A, 0], [Ts C, 1]] [x; z](k) + [B; 0] u(k)

    J = Σ q_y (y − r)² + q_z z² + r_u u²      (weights in mm⁻², (mm·s)⁻², mA⁻²)
    [K_x, K_z] = dlqr(A_a, B_a, diag(Cᵀ q_y C, q_z), r_u)     (python-control)

    u(k) = u_ff(k) − K_x (x̂(k|k) − x_ref(k)) − K_z z(k),   clipped to the valve limits
           and, with ``du_max_mA_s``, to a rate limit

``x̂(k|k)`` is the steady-state Kalman filter in filter form of :class:`~.lqg.LQGController`
(its ``M``, the same estimator noise) run on the fused depth with the command actually
sent. ``x_ref`` is the reference model: the plant model driven by ``u_ff``, the input that
brings its output to ``r`` in one period (the model's stable inverse along the trajectory);
with ``ff_weight`` α < 1 the law uses ``α u_ff + (1 − α) u_ss(r)`` instead (``u_ss`` the
model's steady-state input; the reference model still runs on ``u_ff``).

**The integrator** (``integrate``). ``measured`` (the default) integrates the fused depth's
error against the reference model's output, ``z += Ts (y(k) − C x_ref(k))``: at a steady
state the fused depth equals ``r`` whatever the plant's gain, the integrator supplying what
the feed-forward gets wrong. ``estimate`` (the former law) integrates the estimate's,
``Ts C (x̂ − x_ref)``: with a slow estimator on a plant unlike its model, x̂'s steady state
blends the model and the measurement, and the head settles off by a share of the model's
error (0.1 mm on a 5 mm move with the plant's gain 0.3×: ``tests/central/control/
test_lqi.py``). The design model above is the same for both. Without a measurement the
integrator holds.

**Anti-windup** (conditional integration): when the command was clipped (a valve limit, the
rate limit) and the tracking error would drive the integrator further into the clip, the
integrator holds. A dead band is not seen by the controller: there the integrator keeps
working, which is what carries the command across it.

**Weights**, in physical units: ``q_y`` = 1 per mm² of tracking error; ``q_z`` per (mm·s)²,
setting how fast an offset is integrated away; ``r_u`` per mA², the price of valve current.
They set the closed-loop speed against the amplification of the fused depth's noise into the
command and the head, and against the loop's stability on plants unlike the model; the values
(``central.lqi_*``) were chosen on ``fusion-svc bench control`` (``docs/results/control.md``)
and ``fusion-svc bench control-design`` (``docs/results/control-design.md``: the linear loop
over the plant family; the choice in ``docs/decisions.md`` §4).

**Bumpless start**: the first measurement starts the estimate at the steady state of that
depth, and the integrator where the command equals ``u0_mA`` (the current the valves already
apply, when known; else the model's steady-state current for that depth). A controller
taking a move over on a model fitted to it (:mod:`.refit`) starts from the plant's state
instead, its reference model with it, and its integrator at the bias the fit found
(:meth:`LQIController.initial_state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...model import PUBLISHED, LinearModel
from .lqg import LQGController
from .trajectory import REPLAN_HOLD_TICKS

__all__ = ["INTEGRATE", "LQIState", "LQIOutput", "LQIController"]

#: what the integrator integrates (:class:`LQIController`'s ``integrate``)
INTEGRATE = ("measured", "estimate")


@dataclass(frozen=True, slots=True)
class LQIState:
    """What the controller carries from one tick to the next.

    x_pred : (n,) array or None, x̂(k|k−1), m; None before the first measurement
    z_ms : float, the integral of the tracking error, m·s
    u_prev_mA : float, the model input (deviation) sent during the last period, mA
    u0_mA : float or None, the command to start from (bumpless), mA
    x_ref : (n,) array or None, the reference model's state (m): the state whose output
        follows the reference exactly
    y_past : the estimator's predicted outputs of the last ``delay`` periods, m (oldest first)
    x_start : (n,) array or None, m: the state to start the estimate from at the first
        measurement (None: the steady state of that depth)
    bias_mA : float or None: a takeover on a model fitted to the move under way
        (:meth:`LQIController.initial_state`): the integrator's start, mA; None: a bumpless
        start
    lead : whether the reference model starts at ``x_start`` too (a takeover), else at the
        steady state of the first reference
    held : periods the valves were held (:meth:`LQIController.hold`) since the last step; from
        :data:`~.trajectory.REPLAN_HOLD_TICKS` on, the next step starts the reference model
        again, at rest at its reference
    """

    x_pred: np.ndarray | None = None
    z_ms: float = 0.0
    u_prev_mA: float = 0.0
    u0_mA: float | None = None
    x_ref: np.ndarray | None = None
    y_past: tuple[float, ...] = ()
    x_start: np.ndarray | None = None
    bias_mA: float | None = None
    lead: bool = False
    held: int = 0


@dataclass(frozen=True, slots=True)
class LQIOutput:
    """u_mA : the command, mA, after the limits; y_hat_mm : the filtered depth, mm;
    clipped : whether a limit cut the command; state : the next :class:`LQIState`."""

    u_mA: float
    y_hat_mm: float
    clipped: bool
    state: LQIState


class LQIController:
    """The LQI law of the module docstring. Pure: :meth:`step` returns a new state.

    Parameters
    ----------
    model : the plant model (default the published one)
    q_y_mm2, q_z_mm2s2, r_u_mA2 : LQR weights per mm², per (mm·s)², per mA² (> 0)
    kf_q, kf_r : estimator noise, as :class:`~.lqg.LQGController`
    op_depth_mm, op_current_mA : the model's operating point
    u_min_mA, u_max_mA : command limits, mA
    du_max_mA_s : float or None, rate limit of the command, mA/s (None: none)
    delay : int, periods by which the fused depth lags the head (≥ 0): the measurement is
        compared with the estimator's output of that many periods ago (a Smith-predictor
        form of the filter), so the feedback acts on the model's present state
    integrate : ``measured`` or ``estimate``: what the integrator integrates (module docstring)
    ff_weight : float, 0..1, the share of the reference model's input in the feed-forward

    Attributes
    ----------
    K_x : (n,) feedback gain on the state, mA/m;  K_z : gain on the integral, mA/(m·s)
    closed_loop_poles : eig(A_a − B_a K)
    """

    def __init__(
        self,
        model: LinearModel = PUBLISHED,
        *,
        q_y_mm2: float = 1.0,
        q_z_mm2s2: float = 1.0,
        r_u_mA2: float = 0.01,
        kf_q: float = 0.4511,
        kf_r: float = 0.01,
        op_depth_mm: float = 700.0,
        op_current_mA: float = 100.0,
        u_min_mA: float = -1000.0,
        u_max_mA: float = 1000.0,
        du_max_mA_s: float | None = None,
        delay: int = 0,
        integrate: str = "measured",
        ff_weight: float = 1.0,
    ) -> None:
        import control  # python-control

        for name, v in (("q_y_mm2", q_y_mm2), ("q_z_mm2s2", q_z_mm2s2), ("r_u_mA2", r_u_mA2)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"LQI: {name} expected a finite number > 0, found {v!r}")
        if du_max_mA_s is not None and not (math.isfinite(du_max_mA_s) and du_max_mA_s > 0):
            raise ConfigError(f"LQI: du_max_mA_s expected > 0 mA/s or None, found {du_max_mA_s!r}")
        # the published LQG gives the model in normal form, its steady states and its
        # estimator (filter form); its feedback gain is not designed
        self.base = LQGController(
            model,
            kf_q=kf_q,
            kf_r=kf_r,
            op_depth_mm=op_depth_mm,
            op_current_mA=op_current_mA,
            u_min_mA=u_min_mA,
            u_max_mA=u_max_mA,
            feedback=False,  # its LQR gain is not used (and fails on some models: lqg.py)
        )
        b = self.base
        n = b.A.shape[0]
        self.ts = b.ts
        self.u_min_mA, self.u_max_mA = b.u_min_mA, b.u_max_mA
        self.du_max_mA_s = None if du_max_mA_s is None else float(du_max_mA_s)
        if not (isinstance(delay, int) and 0 <= delay <= 100):
            raise ConfigError(f"LQI: delay expected 0..100 periods, found {delay!r}")
        self.delay = delay
        if integrate not in INTEGRATE:
            raise ConfigError(
                f"LQI: integrate expected one of {', '.join(INTEGRATE)}, found {integrate!r}"
            )
        self.integrate = integrate
        if not (isinstance(ff_weight, (int, float)) and 0.0 <= ff_weight <= 1.0):
            raise ConfigError(f"LQI: ff_weight expected 0..1, found {ff_weight!r}")
        self.ff_weight = float(ff_weight)
        A_a = np.block([[b.A, np.zeros((n, 1))], [self.ts * b.C, np.ones((1, 1))]])
        B_a = np.vstack([b.B, np.zeros((1, 1))])
        Q_a = np.zeros((n + 1, n + 1))
        Q_a[:n, :n] = b.C.T @ b.C * (q_y_mm2 * 1e6)  # per m² of output
        Q_a[n, n] = q_z_mm2s2 * 1e6  # per (m·s)²
        K, _, E = control.dlqr(A_a, B_a, Q_a, float(r_u_mA2))
        K = np.asarray(K, dtype=float).reshape(1, n + 1)
        self.K_x, self.K_z = K[0, :n].copy(), float(K[0, n])
        self.closed_loop_poles = np.asarray(E)
        self.weights = {"q_y_mm2": q_y_mm2, "q_z_mm2s2": q_z_mm2s2, "r_u_mA2": r_u_mA2}
        self._cb = float((b.C @ b.B).item())
        if b.D != 0.0 or abs(self._cb) < 1e-15:
            raise ConfigError(
                "LQI: the reference model needs a plant of relative degree 1 "
                f"(D = 0, C B ≠ 0); found D = {b.D!r}, C B = {self._cb!r}"
            )
        zeros = np.roots(np.poly(b.A - b.B @ b.C @ b.A / self._cb))
        if np.any(np.abs(zeros) >= 1.0):
            raise ConfigError(
                f"LQI: the model's inverse is unstable (zeros {zeros.tolist()}): "
                "its reference model cannot follow a reference"
            )

    def initial_state(
        self,
        *,
        u0_mA: float | None = None,
        x0: np.ndarray | None = None,
        bias_mA: float | None = None,
    ) -> LQIState:
        """The state before any measurement; ``u0_mA``: the command to start from; ``x0``: the
        model state (m) the plant is in, when known (a controller taking over from another,
        :mod:`.refit`), else the steady state of the first depth measured is assumed.

        ``bias_mA`` (with ``x0``): a takeover on a model *fitted* to the move under way. Its
        reference model starts at ``x0`` too, so the feed-forward steers the fitted model from
        the state the plant is in (its motion included) along the reference, and the
        integrator starts supplying ``bias_mA`` (what the fitted model says the plant needs
        beyond it at rest: a leak, a weight), not where the command does not jump: the old
        controller's integrator held the old model's error, which the new one would have to
        unwind through its slow integral action (``docs/decisions.md`` §4f)."""
        x = None if x0 is None else np.asarray(x0, dtype=float).reshape(self.base.A.shape[0])
        if bias_mA is not None and x is None:
            raise ValueError("LQI: a takeover (bias_mA) needs the plant's state x0")
        return LQIState(u0_mA=u0_mA, x_start=x, bias_mA=bias_mA, lead=bias_mA is not None)

    def _limit(self, u: float, u_prev: float) -> float:
        lo, hi = self.u_min_mA, self.u_max_mA
        if self.du_max_mA_s is not None:
            du = self.du_max_mA_s * self.ts
            lo, hi = max(lo, u_prev - du), min(hi, u_prev + du)
        return min(max(u, lo), hi)

    def step(self, state: LQIState, y_mm: float | None, ref_mm: float) -> LQIOutput:
        """One control period: measurement update with ``y_mm`` (mm, None: no measurement),
        control law for the reference ``ref_mm`` (mm), integrator, time update. The first
        step needs a measurement (ValueError otherwise), unless the start state is known
        (:meth:`initial_state`'s ``x0``)."""
        b = self.base
        z = state.z_ms
        if state.x_pred is None:
            if y_mm is None and state.x_start is None:
                raise ValueError("y_mm: the first LQI step needs a measurement, found None")
            y_first = y_mm
            if y_first is None:  # a known start state (a controller taking over): its depth
                y_first = b.y0_mm + 1000.0 * float((b.C @ state.x_start).item())
            x_prior, u_here = b.target(y_first)
            x_ref, _ = b.target(ref_mm)
            if state.x_start is not None:  # the plant's state is known: the estimate starts there
                x_prior = state.x_start
                if state.lead:  # a takeover: the reference model too
                    x_ref = state.x_start
            u_prev = u_here if state.u0_mA is None else state.u0_mA - b.u_offset_mA
        else:
            x_prior, u_prev, x_ref = state.x_pred, state.u_prev_mA, state.x_ref
            if state.held >= REPLAN_HOLD_TICKS:
                # after a long hold the move is planned again at rest from where the head is
                # (the core, a refit): the reference model starts at rest at its reference
                # (left where the hold found it, the feed-forward steered the model along the
                # old plan while the head had sunk, and a 1 s e-stop in a 10 mm raise swung the
                # head 10 mm past the set-point; at the plant's state instead, the feed-forward
                # was asked to stop its sinking in one period: both valves at their limits in
                # turn); after a shorter one the plan goes on, and the reference model with it
                x_ref = b.target(ref_mm)[0]
        if y_mm is not None:
            y = (float(y_mm) - b.y0_mm) / 1000.0
            y_pred = float((b.C @ x_prior).item())
            past = state.y_past if len(state.y_past) == self.delay else (y_pred,) * self.delay
            innov = y - (past[0] if self.delay else y_pred) - b.D * u_prev
            dx = b.M[:, 0] * innov
            x_hat = x_prior + dx
            # the correction moves the remembered outputs too (they are the same model's)
            past = tuple(p + float((b.C @ dx).item()) for p in past)
        else:
            x_hat = x_prior
            past = state.y_past if len(state.y_past) == self.delay else ()
        # the reference model: the input that brings its output to ref_mm in one period
        r = (float(ref_mm) - b.y0_mm) / 1000.0
        u_ff = (r - float((b.C @ b.A @ x_ref).item())) / self._cb
        # the share ff_weight of the reference model's input, the rest its steady-state input
        u_fw = (
            u_ff
            if self.ff_weight == 1.0
            else (self.ff_weight * u_ff + (1.0 - self.ff_weight) * b.target(ref_mm)[1])
        )
        if state.x_pred is None and state.bias_mA is not None:  # a takeover: the bias
            z = -float(state.bias_mA) / self.K_z
        elif state.x_pred is None:  # bumpless: the integrator where the law gives u_prev now
            z = float((u_fw - self.K_x @ (x_hat - x_ref) - u_prev) / self.K_z)
        u_raw = u_fw - float(self.K_x @ (x_hat - x_ref)) - self.K_z * z
        v = self._limit(b.u_offset_mA + u_raw, b.u_offset_mA + u_prev) - b.u_offset_mA
        clipped = v != u_raw
        if self.integrate == "estimate":
            dz = self.ts * float((b.C @ (x_hat - x_ref)).item())
        elif y_mm is not None:  # the fused depth against the reference model's output
            dz = self.ts * (y - float((b.C @ x_ref).item()))
        else:  # no measurement: the integrator holds
            dz = 0.0
        # conditional integration: hold the integrator if it would push further into the clip
        # (u falls as z grows: du/dz = −K_z)
        if not (clipped and (u_raw - v) * (-self.K_z * dz) > 0):
            z += dz
        y_hat_mm = b.y0_mm + 1000.0 * float((b.C @ x_hat).item())
        y_now = float((b.C @ x_hat).item())
        past = past if len(past) == self.delay else (y_now,) * self.delay
        nxt = LQIState(
            y_past=(past + (y_now,))[1:] if self.delay else (),
            x_pred=b.A @ x_hat + b.B[:, 0] * v,
            z_ms=z,
            u_prev_mA=v,
            x_ref=b.A @ x_ref + b.B[:, 0] * u_ff,
        )
        return LQIOutput(u_mA=b.u_offset_mA + v, y_hat_mm=y_hat_mm, clipped=clipped, state=nxt)

    def hold(self, state: LQIState) -> LQIState:
        """One period with the valves closed (command 0 mA) and no measurement: the time
        update with the model input ``−u_offset_mA``; the integrator holds."""
        b = self.base
        v = -b.u_offset_mA
        if state.x_pred is None:  # not started: a known start state moves on with the valves
            if state.x_start is None:
                return state
            # the command to start from stays, as a started controller's integrator holds
            # (from 0 mA the integrator started a whole rest current short: found in review);
            # a takeover's reference model no longer starts at the plant's state (the plant
            # has moved on with the valves closed, off any plan: its caller plans again from
            # where it is; started at it, the feed-forward was asked to close the drift in one
            # period: found in review), its integrator still at the bias
            return LQIState(
                u0_mA=state.u0_mA,
                x_start=b.A @ state.x_start + b.B[:, 0] * v,
                bias_mA=state.bias_mA,
            )
        return LQIState(
            x_pred=b.A @ state.x_pred + b.B[:, 0] * v,
            z_ms=state.z_ms,
            u_prev_mA=v,
            x_ref=state.x_ref,
            held=state.held + 1,
        )

    def beam_hold_reason(self, state: Any) -> str:
        """Never: tracking is what the beam waits for (the core's gates judge it)."""
        return ""

    def describe(self) -> dict[str, Any]:
        """Gains and poles, as plain lists (for logs and status files)."""
        return {
            "controller": "lqi",
            "K_x_mA_per_m": self.K_x.tolist(),
            "K_z_mA_per_m_s": self.K_z,
            "closed_loop_poles": [
                [float(z.real), float(z.imag)] for z in np.asarray(self.closed_loop_poles)
            ],
            "weights": self.weights,
            "du_max_mA_s": self.du_max_mA_s,
            "integrate": self.integrate,
            "ff_weight": self.ff_weight,
            "ts_s": self.ts,
        }
