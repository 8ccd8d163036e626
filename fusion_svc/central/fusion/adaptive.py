"""``adaptive``: an IMM of a quiet and a moving head on the raw measurements, noise estimated.

The ``centralized`` filter (:mod:`.centralized`) is optimal only if its model is right, and two
parts of it are not: the trackers' declared ``R`` is several times the cameras' real noise,
and their process noise (σ_a² = 2000 mm²/s⁴, a head that may accelerate at ~45 mm/s²) is
meant for fast local tracks, not for a head resting on a bladder whose dynamics are slow (the
published model's time constant is ~8 s). Method ``adaptive`` keeps the centralized structure
(every raw ``z_i`` in capture order, the same replay window for late frames) and fixes both:

- **Noise**: each ``z_i`` enters with ``R̂_i`` estimated from its tracker's innovations
  (:class:`~fusion_svc.central.fusion.noise.NoiseEstimator`), not the declared ``R_i``.
- **Motion**: an interacting multiple model (IMM, Blom & Bar-Shalom 1988) of two constant-
  velocity models with continuous white-noise acceleration
  (:func:`~fusion_svc.central.fusion.noise.cwna_noise`): *quiet* (density ``q_quiet``, the head
  at rest or drifting with the bladder) and *moving* (``q_move``, a repositioning such as the
  10 mm raise), with a Markov switch of mean sojourn times ``tau_quiet`` / ``tau_move``:
  ``p_ij(Δt) = 1 − e^{−Δt/τ_i}`` (i ≠ j). Per measurement: mixing
  ``μ_{i|j} = p_ij μ_i / c_j``, ``c_j = Σ_i p_ij μ_i``; each model's KF predict and update;
  ``μ_j ∝ c_j 𝒩(ν_j; 0, S_j)``. The output is the moment-matched mixture
  ``x = Σ μ_j x_j``, ``P = Σ μ_j (P_j + (x_j − x)(x_j − x)ᵀ)``, so the covariance also holds
  the models' disagreement during a move.
- **Unresolved disagreement**: a camera bias is not a motion, and no motion model can
  absorb it. The fused depth is then off by ``w_i b`` (the biased camera's weight times its
  bias). The depth difference of the two cameras is tracked with an exponentially weighted
  mean ``d̄`` (time constant ``tau_diff``) of known variance ``σ_d̄² = Σ_i α_i/(2−α_i) R̂_i``;
  its excess over noise enters the fused depth variance:
  ``P_dd += w_max² · max(0, d̄² − 9 σ_d̄²)`` (beyond 3σ: 2σ would trip by chance 5 % of the
  time and make the estimate needlessly cautious), ``w_max = max_i R̂_j/(R̂_1 + R̂_2)`` (either
  camera may be the wrong one). The estimate stays where it is (the disagreement flag of
  :mod:`~fusion_svc.central.gate.cusum` holds the beam); only its claimed precision drops. Once the
  disagreement test names the shifted camera, central leaves it out of the fusion
  (:class:`~fusion_svc.central.gate.camera_gate.ShiftedCamera`) and the estimate rests on the other.

Only measurements the tracker accepted enter (``K`` not None, or a tracker's first frame);
the trackers gate outliers at 5σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ...config import SENSORS, CentralConfig
from ...wire import TrackFrame
from .base import FusedEstimate
from .centralized import CentralizedFuser
from .noise import NoiseEstimator, accepted_measurement

__all__ = [
    "ImmParams",
    "ImmState",
    "Model",
    "AdaptiveFuser",
    "imm_predict",
    "imm_update",
    "imm_combine",
    "mode_posterior",
    "switch_probabilities",
]

_MU_FLOOR = 1e-6
#: central's configuration defaults, the one place the IMM's default settings are written
_CFG = {f.name: f.default for f in fields(CentralConfig)}


@dataclass(frozen=True, slots=True)
class ImmParams:
    """Settings of :class:`AdaptiveFuser` (defaults: ``CentralConfig.fusion_*``).

    q_quiet, q_move : float, mm²/s³, CWNA densities of the two models
    tau_quiet, tau_move : float, s, mean sojourn times of the Markov switch
    tau_diff : float, s, time constant of the camera-difference mean
    noise_window_s : float, s, forgetting time constant of ``R̂``
    slow : ``((sensor, var mm², tau s), …)``, each camera's slow (Gauss–Markov) depth error,
        modelled as a state by :class:`~.slow.SlowErrorFuser`; empty: white noise only
    """

    q_quiet: float = _CFG["fusion_q_quiet"]
    q_move: float = _CFG["fusion_q_move"]
    tau_quiet: float = _CFG["fusion_tau_quiet_s"]
    tau_move: float = _CFG["fusion_tau_move_s"]
    tau_diff: float = 1.0
    noise_window_s: float = _CFG["noise_window_s"]
    slow: tuple[tuple[str, float, float], ...] = ()

    def __post_init__(self) -> None:
        for k in ("q_quiet", "q_move", "tau_quiet", "tau_move", "tau_diff", "noise_window_s"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: expected a finite number > 0, found {v!r}")
        for row in self.slow:
            ok = (
                isinstance(row, tuple)
                and len(row) == 3
                and isinstance(row[0], str)
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in row[1:])
                and row[1] > 0
                and row[2] > 0
            )
            if not ok:
                raise ValueError(f"slow: expected (sensor, var mm² > 0, tau s > 0), found {row!r}")
        if len({row[0] for row in self.slow}) != len(self.slow):
            raise ValueError(f"slow: a sensor is listed twice in {self.slow!r}")
        if not self.q_quiet < self.q_move:
            raise ValueError(
                f"q_quiet: expected < q_move = {self.q_move!r}, found {self.q_quiet!r}"
            )


#: one model's state: (d mm, ḋ mm/s, P_dd mm², P_dḋ mm²/s, P_ḋḋ mm²/s²)
Model = tuple[float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class ImmState:
    """IMM state at time ``t`` (s): each model's :data:`Model` and the mode probabilities
    ``mu`` (quiet, moving). Plain floats: the filter runs per measurement and per tick over
    the replay window, where 2×2 numpy calls would cost several times more."""

    t: float
    models: tuple[Model, ...]
    mu: tuple[float, ...]


def switch_probabilities(
    dt: float, p: ImmParams
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The Markov switch over ``dt`` s: ``((p_qq, p_qm), (p_mq, p_mm))``,
    ``p_ij = 1 − e^{−Δt/τ_i}`` (i ≠ j)."""
    a, b = -math.expm1(-dt / p.tau_quiet), -math.expm1(-dt / p.tau_move)
    return (1.0 - a, a), (b, 1.0 - b)


def imm_predict(s: ImmState, t: float, p: ImmParams) -> ImmState:
    """Mixing and each model's prediction from ``s.t`` to ``t`` (``mu`` becomes ``c``)::

    c_j = Σ_i p_ij μ_i,  x0_j = Σ_i μ_{i|j} x_i,  P0_j = Σ_i μ_{i|j} (P_i + δδᵀ)
    x_j = F x0_j,  P_j = F P0_j Fᵀ + Q_j(Δt)   (CWNA, density q_j)
    """
    dt = max(0.0, t - s.t)
    sw = switch_probabilities(dt, p)
    m = len(s.mu)
    out: list[Model] = []
    cs: list[float] = []
    for j, q in enumerate((p.q_quiet, p.q_move)):
        c = sum(sw[i][j] * s.mu[i] for i in range(m))
        w = [sw[i][j] * s.mu[i] / c for i in range(m)]
        d0 = sum(w[i] * s.models[i][0] for i in range(m))
        v0 = sum(w[i] * s.models[i][1] for i in range(m))
        a = b = cc = 0.0
        for i in range(m):
            di, vi, ai, bi, ci = s.models[i]
            ed, ev = di - d0, vi - v0
            a += w[i] * (ai + ed * ed)
            b += w[i] * (bi + ed * ev)
            cc += w[i] * (ci + ev * ev)
        dt2 = dt * dt
        out.append(
            (
                d0 + dt * v0,
                v0,
                a + 2.0 * dt * b + dt2 * cc + q * dt2 * dt / 3.0,
                b + dt * cc + q * dt2 / 2.0,
                cc + q * dt,
            )
        )
        cs.append(c)
    return ImmState(max(s.t, t), tuple(out), tuple(cs))


def imm_update(s: ImmState, z: float, R: float) -> ImmState:
    """Each model's KF update with depth ``z`` (mm, variance ``R`` mm²) and the mode
    probabilities ``μ_j ∝ c_j 𝒩(ν_j; 0, S_j)``, ``S_j = P_dd,j + R``."""
    out: list[Model] = []
    logL: list[float] = []
    for d, v, a, b, c in s.models:
        S = a + R
        nu = z - d
        logL.append(-0.5 * (nu * nu / S + math.log(2.0 * math.pi * S)))
        kd, kv = a / S, b / S
        out.append((d + kd * nu, v + kv * nu, a - kd * a, b - kd * b, c - kv * b))
    return ImmState(s.t, tuple(out), mode_posterior(s.mu, logL))


def mode_posterior(c: tuple[float, ...], logL: list[float]) -> tuple[float, ...]:
    """``μ_j ∝ c_j L_j`` from the predicted mode probabilities ``c`` and each model's
    log-likelihood, each kept above a floor of 10⁻⁶ (a mode never dies out)."""
    top = max(logL)
    w = [max(mu * math.exp(L - top), 0.0) for mu, L in zip(c, logL, strict=True)]
    tot = sum(w)
    mu = [max(x / tot, _MU_FLOOR) for x in w]
    tot = sum(mu)
    return tuple(x / tot for x in mu)


def imm_combine(s: ImmState) -> tuple[np.ndarray, np.ndarray]:
    """Moment-matched mixture ``(x, P)`` of the models (arrays (2,), (2, 2))."""
    d = sum(mu * m[0] for mu, m in zip(s.mu, s.models, strict=True))
    v = sum(mu * m[1] for mu, m in zip(s.mu, s.models, strict=True))
    a = b = c = 0.0
    for mu, (di, vi, ai, bi, ci) in zip(s.mu, s.models, strict=True):
        ed, ev = di - d, vi - v
        a += mu * (ai + ed * ed)
        b += mu * (bi + ed * ev)
        c += mu * (ci + ev * ev)
    return np.array([d, v]), np.array([[a, b], [b, c]])


@dataclass(slots=True)
class _Diff:
    """One sensor's exponentially weighted mean depth (for the disagreement inflation)."""

    src: str
    t0: float
    t: float
    mean: float
    var_factor: float  # α/(2 − α) of the latest step


class AdaptiveFuser(CentralizedFuser):
    """IMM on the raw measurements with estimated noise; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, the trackers' σ_a² (kept for the base class; this filter's
        motion models are the IMM's)
    params : the IMM and noise settings
    window_s : float, s, how long measurements stay re-orderable
    """

    def __init__(
        self, *, sigma_a2: float, params: ImmParams | None = None, window_s: float = 0.3
    ) -> None:
        super().__init__(sigma_a2=sigma_a2, window_s=window_s)
        self.params = params or ImmParams()
        self.noise = NoiseEstimator(q=self.params.q_quiet, window_s=self.params.noise_window_s)
        self._diff: dict[str, _Diff] = {}

    # --- the hooks of CentralizedFuser --------------------------------------------------
    def _accepted(self, frame: TrackFrame) -> None:
        self.noise.add(frame)
        if self._measurement(frame) is None:
            return
        z, t = float(frame.z), frame.t_capture  # type: ignore[arg-type]
        d = self._diff.get(frame.sensor)
        if d is None or d.src != frame.src or frame.seq == 0 or t - d.t > 0.5:
            self._diff[frame.sensor] = _Diff(frame.src, t, t, z, 1.0)
            return
        a = 1.0 - math.exp(-(t - d.t) / self.params.tau_diff)
        d.mean += a * (z - d.mean)
        d.t, d.var_factor = t, a / (2.0 - a)

    def _measurement(self, frame: TrackFrame) -> tuple[float, float] | None:
        z = accepted_measurement(frame)
        return None if z is None else (z, self.noise.R(frame.sensor, frame.R))

    def _initial(self, frame: TrackFrame) -> ImmState:
        (d, v), ((a, b), (_, c)) = frame.x, frame.P
        m = (float(d), float(v), float(a), float(b), float(c))
        return ImmState(frame.t_capture, (m, m), (0.5, 0.5))

    def _step(self, state: ImmState, te: float, sensor: str, z: float, R: float) -> ImmState:
        return imm_update(imm_predict(state, te, self.params), z, R)

    def _output(self, state: ImmState, t: float) -> tuple[np.ndarray, np.ndarray]:
        return imm_combine(imm_predict(state, t, self.params))

    @staticmethod
    def _time(state: ImmState) -> float:
        return state.t

    def diagnostics(self) -> dict[str, object]:
        return {
            "noise_R_mm2": {s: round(self.noise.R(s), 3) for s in SENSORS if self.noise.samples(s)},
            "cross_cov": None,
        }

    # --- the estimate, with the unresolved disagreement -----------------------------------
    def disagreement_var(self, sensors: tuple[str, ...]) -> float:
        """The depth variance added for the cameras' unexplained difference (mm²; 0 unless
        both of ``sensors`` have a settled mean)."""
        if len(sensors) != 2 or not all(s in self._diff for s in sensors):
            return 0.0
        a, b = (self._diff[s] for s in sensors)
        settled = 2.0 * self.params.tau_diff
        if min(a.t - a.t0, b.t - b.t0) < settled or abs(a.t - b.t) > 0.2:
            return 0.0
        Ra, Rb = (self.noise.R(s) for s in sensors)
        var_d = a.var_factor * Ra + b.var_factor * Rb
        w = max(Ra, Rb) / (Ra + Rb)
        return w * w * max(0.0, (a.mean - b.mean) ** 2 - 9.0 * var_d)

    def estimate(self, t: float, sensors) -> FusedEstimate | None:
        est = super().estimate(t, sensors)
        if est is None:
            return None
        extra = self.disagreement_var(est.sensors)
        if extra > 0.0:
            P = est.P.copy()
            P[0, 0] += extra
            est = FusedEstimate(est.t, est.x, P, est.sensors, est.t_capture_oldest)
        return est
