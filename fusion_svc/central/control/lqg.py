"""The published LQG controller of the bladder: LQR state feedback on a steady-state Kalman filter.

Model (y in metres of deviation from the plant's zero-flow depth, u in mA, period Ts)::

    x(k+1) = A x(k) + B u(k),   y(k) = C x(k) + D u(k),   depth_mm = y0_mm + 1000·y

LQR (``control.dlqr``) minimises Σ xᵀ Q x + u R u with Q = ``lqr_q``·I, R = ``lqr_r`` and gives
the gain ``K`` of ``u = −K x``. The estimator is the steady-state Kalman filter for process
noise Qe = ``kf_q``·I (G = I) and measurement noise Re = ``kf_r``. ``control.dlqe`` returns the
*predictor* gain ``L = A P Cᵀ (C P Cᵀ + Re)⁻¹`` and the a-priori covariance ``P``; this module
runs the *filter* form with ``M = P Cᵀ (C P Cᵀ + Re)⁻¹`` (so ``L = A M``)::

    measurement update   x̂(k|k)   = x̂(k|k−1) + M (y(k) − C x̂(k|k−1) − D u(k−1))
    control              u(k)     = u_ss(r) − K (x̂(k|k) − x_ss(r)),  clipped to [u_min, u_max]
    time update          x̂(k+1|k) = A x̂(k|k) + B u(k)

``(x_ss, u_ss)`` is the steady state whose output is the reference ``r`` (metres):
``[[A − I, B], [C, D]] [x_ss; u_ss] = [0; r]``. ``D u(k−1)``: the output sampled at tick k is
produced by the input still applied, the previous one (computation delay; D = 0 for the
published model). The offset ``y0_mm`` is derived from an operating point known to central
(``op_depth_mm`` at ``op_current_mA``): ``y0_mm = op_depth_mm − 1000·dc_gain·op_current_mA``.
A model identified about its own operating point (``u_offset_mA``/``y_offset_m`` of
:class:`~fusion_svc.model.LinearModel`, not both zero) is used as such: ``y0_mm =
1000·y_offset_m`` and the command is ``u_offset_mA + u``. The Hammerstein input map of such a
model, if any, is the actuator's business (it linearises the valve), not the controller's.

On the published model, the published weights give a feedback gain ``K`` of under 1 mA per
metre and closed-loop poles at the plant's own open-loop poles: tracking comes from the
feed-forward ``u_ss(r)`` alone, and the loop settles at the plant's own open-loop speed
(``describe()`` gives the gains and poles; central logs them at start-up). This is
implemented as published, not retuned.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...model import PUBLISHED, LinearModel, load_model

__all__ = ["LQGState", "LQGOutput", "LQGController", "load_controller_model"]


@dataclass(frozen=True, slots=True)
class LQGState:
    """What the controller carries from one tick to the next.

    x_pred : (n,) array or None, x̂(k|k−1) in model units (m); None before the first measurement
    u_prev_mA : float, the model input (deviation) applied during the last period, mA
    """

    x_pred: np.ndarray | None = None
    u_prev_mA: float = 0.0


@dataclass(frozen=True, slots=True)
class LQGOutput:
    """One control step: the command, the filtered estimate and the next state.

    u_mA : float, mA, signed valve current (> 0 inlet, < 0 outlet), after clipping
    x_hat : (n,) array, x̂(k|k) in model units (m)
    y_hat_mm : float, mm, the estimated depth ``y0_mm + 1000·C x̂(k|k)``
    state : :class:`LQGState` to pass to the next step
    """

    u_mA: float
    x_hat: np.ndarray
    y_hat_mm: float
    state: LQGState


def _as_matrix(name: str, value: Any, shape: tuple[int, int]) -> np.ndarray:
    m = np.array(value, ndmin=2, dtype=float)
    if m.shape != shape:
        raise ConfigError(f"LQG model: {name} expected shape {shape}, found {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ConfigError(f"LQG model: {name} expected finite values, found {m.tolist()}")
    return m


class LQGController:
    """The LQG law of the module docstring. Pure: :meth:`step` returns a new state.

    Parameters
    ----------
    model : :class:`~fusion_svc.model.LinearModel`, single input, single output (default
        :data:`~fusion_svc.model.PUBLISHED`)
    lqr_q, lqr_r : LQR weights, Q = lqr_q·I (per m²), R = lqr_r (per mA²)
    kf_q, kf_r : estimator noise, Qe = kf_q·I (m²), Re = kf_r (m²)
    op_depth_mm, op_current_mA : operating point (depth held by that inlet current)
    u_min_mA, u_max_mA : command limits, mA (the actuator's outlet/inlet limits)
    feedback : whether to design the LQR gain ``K`` (False: a model, steady states and
        estimator only, as :class:`~.lqi.LQIController` uses it; :meth:`step` then raises
        ValueError). Off, a model on which python-control's Riccati solver fails for the
        published weights (found: the published model with its time constants × 0.7) still
        gives its estimator

    Attributes
    ----------
    K : (1, n) LQR gain, mA/m (None with ``feedback`` False)
    M : (n, 1) filter gain;   L : (n, 1) predictor gain = A M
    P_pred : (n, n) steady-state a-priori error covariance, m²
    y0_mm : float, depth at y = 0 (the zero-flow depth, or the model's y_offset), mm
    u_offset_mA : float, the model's input offset (0 for the published model), mA
    closed_loop_poles : eig(A − B K) (None with ``feedback`` False)
    estimator_poles : eig(A − L C)
    """

    def __init__(
        self,
        model: LinearModel = PUBLISHED,
        *,
        lqr_q: float = 1.0566,
        lqr_r: float = 0.058006,
        kf_q: float = 0.4511,
        kf_r: float = 0.01,
        op_depth_mm: float = 700.0,
        op_current_mA: float = 100.0,
        u_min_mA: float = -1000.0,
        u_max_mA: float = 1000.0,
        feedback: bool = True,
    ) -> None:
        import control  # python-control: imported here so fusion-only users need not load it

        A = np.array(model.A, ndmin=2, dtype=float)
        n = A.shape[0]
        self.A = _as_matrix("A", A, (n, n))
        self.B = _as_matrix("B", model.B, (n, 1))
        self.C = _as_matrix("C", model.C, (1, n))
        self.D = float(model.D)
        for name, v in (("lqr_q", lqr_q), ("lqr_r", lqr_r), ("kf_q", kf_q), ("kf_r", kf_r)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"LQG: {name} expected a finite number > 0, found {v!r}")
        if not u_min_mA < u_max_mA:
            raise ConfigError(
                f"LQG: u_min_mA < u_max_mA expected, found {u_min_mA!r} >= {u_max_mA!r}"
            )
        self.model = model
        self.ts = float(model.ts)
        self.u_min_mA = float(u_min_mA)
        self.u_max_mA = float(u_max_mA)
        self.K: np.ndarray | None = None
        self.closed_loop_poles: np.ndarray | None = None
        if feedback:
            K, _, E = control.dlqr(self.A, self.B, lqr_q * np.eye(n), lqr_r)
            self.K = np.asarray(K, dtype=float).reshape(1, n)
            self.closed_loop_poles = np.asarray(E)
        L, P, Ee = control.dlqe(self.A, np.eye(n), self.C, kf_q * np.eye(n), kf_r)
        self.P_pred = np.asarray(P, dtype=float)
        S = float((self.C @ self.P_pred @ self.C.T).item()) + kf_r
        self.M = self.P_pred @ self.C.T / S
        self.L = np.asarray(L, dtype=float).reshape(n, 1)
        self.estimator_poles = np.asarray(Ee)
        self._ref_solve = np.block([[self.A - np.eye(n), self.B], [self.C, np.array([[self.D]])]])
        if abs(np.linalg.det(self._ref_solve)) < 1e-15:
            raise ConfigError(
                "LQG model: no steady state reaches a given output "
                "([[A − I, B], [C, D]] is singular)"
            )
        if model.u_offset_mA or model.y_offset_m:
            self.y0_mm = 1000.0 * float(model.y_offset_m)
            self.u_offset_mA = float(model.u_offset_mA)
        else:
            dc = float(self.model.dc_gain_m_per_mA)
            self.y0_mm = float(op_depth_mm) - 1000.0 * dc * float(op_current_mA)
            self.u_offset_mA = 0.0

    # ------------------------------------------------------------ steps

    def target(self, ref_mm: float) -> tuple[np.ndarray, float]:
        """``(x_ss, u_ss)``: the steady state whose depth is ``ref_mm``: state in model units
        (m), ``u_ss`` the model's input deviation, mA (the command is ``u_offset_mA + u_ss``)."""
        n = self.A.shape[0]
        r = (float(ref_mm) - self.y0_mm) / 1000.0
        sol = np.linalg.solve(self._ref_solve, np.r_[np.zeros(n), r])
        return sol[:n], float(sol[n])

    def initial_state(self, *, u0_mA: float | None = None) -> LQGState:
        """The state before any measurement. ``u0_mA`` (the current applied now) is not used:
        the published design starts at the steady state of the first measured depth."""
        return LQGState()

    def step(self, state: LQGState, y_mm: float | None, ref_mm: float) -> LQGOutput:
        """One control period: measurement update with ``y_mm``, control law, time update.

        Parameters
        ----------
        state : the state returned by the previous step (or :meth:`initial_state`)
        y_mm : float or None, mm, measured (fused) depth; None: no measurement this period
        ref_mm : float, mm, reference depth

        The first measurement initialises the estimate at the steady state of that depth
        (bumpless start). Raises ValueError if the first step has no measurement.
        """
        if state.x_pred is None:
            if y_mm is None:
                raise ValueError("y_mm: the first LQG step needs a measurement, found None")
            x_prior, _ = self.target(y_mm)
        else:
            x_prior = state.x_pred
        if y_mm is not None:
            y = (float(y_mm) - self.y0_mm) / 1000.0
            innov = y - float((self.C @ x_prior).item()) - self.D * state.u_prev_mA
            x_hat = x_prior + self.M[:, 0] * innov
        else:
            x_hat = x_prior
        x_ss, u_ss = self.target(ref_mm)
        if self.K is None:
            raise ValueError("LQG: built with feedback=False, it has no control law")
        u = self.u_offset_mA + u_ss - float((self.K @ (x_hat - x_ss)).item())
        u = min(max(u, self.u_min_mA), self.u_max_mA)
        v = u - self.u_offset_mA
        y_hat_mm = self.y0_mm + 1000.0 * float((self.C @ x_hat).item())
        nxt = LQGState(x_pred=self.A @ x_hat + self.B[:, 0] * v, u_prev_mA=v)
        return LQGOutput(u_mA=u, x_hat=x_hat, y_hat_mm=y_hat_mm, state=nxt)

    def hold(self, state: LQGState) -> LQGState:
        """One period with the valves closed (command 0 mA) and no measurement: time update
        with the model input ``−u_offset_mA``."""
        if state.x_pred is None:
            return state
        v = -self.u_offset_mA
        return LQGState(x_pred=self.A @ state.x_pred + self.B[:, 0] * v, u_prev_mA=v)

    def beam_hold_reason(self, state: Any) -> str:
        """Never: tracking is what the beam waits for (the core's gates judge it)."""
        return ""

    def describe(self) -> dict[str, Any]:
        """Gains and poles, as plain lists (for logs and status files)."""

        def cplx(v: np.ndarray) -> list[Any]:
            return [[float(z.real), float(z.imag)] for z in np.asarray(v, dtype=complex)]

        return {
            "K_mA_per_m": None if self.K is None else self.K[0].tolist(),
            "M": self.M[:, 0].tolist(),
            "L": self.L[:, 0].tolist(),
            "closed_loop_poles": (
                None if self.closed_loop_poles is None else cplx(self.closed_loop_poles)
            ),
            "estimator_poles": cplx(self.estimator_poles),
            "y0_mm": self.y0_mm,
            "ts_s": self.ts,
        }


def load_controller_model(path: str) -> LinearModel:
    """The controller's model: ``path`` ('' → :data:`~fusion_svc.model.PUBLISHED`), a
    ``model.toml`` written by ``sysid fit`` (read with :func:`fusion_svc.model.load_model`)."""
    if not path:
        return PUBLISHED
    return load_model(path)
