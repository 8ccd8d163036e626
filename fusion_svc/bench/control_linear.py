"""``lqi``'s linear closed loop over the plant family, and noise-free runs of the bench's cases.

Pure and deterministic (no camera noise is drawn, no fusion is run): what ``fusion-svc bench
control-design`` (:mod:`.control_design`) judges ``lqi``'s settings on, in seconds;
``bench control`` confirms a choice with the cameras' noise and the real fusion.

The loop, per control period ``Ts`` (as :mod:`.closed_loop` closes it)::

    plant      x(k+1) = A_p x(k) + B_p u(k−1)          (one period of computation delay)
    fused      the fused depth as a constant-velocity Kalman filter in steady state on the
               plant's depth, process noise q (mm²/s³), one measurement per period of
               variance R_eff = (1/σ²_xbox + 1/σ²_v2)⁻¹ / (30 Hz · Ts): the ``adaptive``
               fusion's two modes, q = ``central.fusion_q_quiet`` (at rest) and
               ``fusion_q_move`` (moving); or ``none`` (the true depth)
    lqi        :meth:`~fusion_svc.central.control.lqi.LQIController.step` without its limits
               (the same gains, estimator, delay and integrator), about a constant reference

Per plant × fused-depth model (:func:`loop_summary`): the closed loop's largest pole modulus,
its slowest time constant (s) and that pole's oscillation period, and the stationary rms of
the true depth (mm) and of the command (mA) that the fused depth's noise alone makes (a
discrete Lyapunov equation on the white measurement noise: the fusion's slow errors are not
in it, so the bench's rms is larger). Per case (:func:`deterministic_case`): the bench's
metrics (:func:`~fusion_svc.bench.control_scoring.score_trace`) of one noise-free run of the
real controller, trajectory, valve limits and plant, with the fused depth the linear filter.
What each case's plant allows is :func:`~fusion_svc.bench.plants.reachable`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from ..central.control.lqg import load_controller_model
from ..central.control.lqi import LQIController
from ..central.control.reference import parse_ref_script
from ..central.control.trajectory import Trajectory, TrajectoryState
from ..config import Config
from ..model import LinearModel
from .closed_loop import Trace
from .control import Case
from .control_scoring import score_trace
from .plants import make_plant
from .scenarios import NOISE_VAR

__all__ = [
    "CAMERA_HZ",
    "ROBUST_PLANTS",
    "r_eff_mm2",
    "fused_depth_filter",
    "lqi_from_config",
    "Loop",
    "loop_matrices",
    "loop_from_tick",
    "loop_summary",
    "slowest_mode",
    "final_offset_mm",
    "deterministic_case",
]

#: each camera's frame rate, Hz
CAMERA_HZ = 30.0
#: the plants the linear analysis closes the loop on
ROBUST_PLANTS = ("nominal", "gain_x0.3", "gain_x3", "slow_x2")


def r_eff_mm2(ts: float) -> float:
    """The variance (mm²) of one measurement per control period carrying what the two cameras
    (:data:`~fusion_svc.bench.scenarios.NOISE_VAR`, :data:`CAMERA_HZ` each) tell in ``ts`` s."""
    pair = 1.0 / sum(1.0 / v for v in NOISE_VAR.values())
    return pair / (CAMERA_HZ * ts)


def fused_depth_filter(q_mm2_s3: float, ts: float, r_mm2: float) -> tuple[np.ndarray, np.ndarray]:
    """``(F, L)``: the steady-state constant-velocity Kalman filter, period ``ts`` (s), white
    acceleration density ``q_mm2_s3``, one measurement of variance ``r_mm2`` per period:
    ``x⁻ = F x``, ``x = x⁻ + L (y − x⁻[0])``, the fused depth ``x[0]``."""
    from scipy.linalg import solve_discrete_are

    F = np.array([[1.0, ts], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Q = q_mm2_s3 * np.array([[ts**3 / 3, ts**2 / 2], [ts**2 / 2, ts]])
    P = solve_discrete_are(F.T, H.T, Q, np.array([[r_mm2]]))
    return F, (P @ H.T / (H @ P @ H.T + r_mm2))[:, 0]


def lqi_from_config(cfg: Config, **weights: Any) -> LQIController:
    """``lqi`` as :func:`~fusion_svc.central.build.build_core` designs it from ``cfg``
    (``weights``: keyword arguments of :class:`LQIController` that override it)."""
    c = cfg.central
    kw: dict[str, Any] = dict(
        q_y_mm2=c.lqi_q_y_mm2,
        q_z_mm2s2=c.lqi_q_z_mm2s2,
        r_u_mA2=c.lqi_r_u_mA2,
        kf_q=c.lqi_kf_q_mm2 * 1e-6,
        kf_r=c.lqi_kf_r_mm2 * 1e-6,
        du_max_mA_s=c.lqi_du_max_mA_s or None,
        delay=round(c.lqi_delay_s / c.ts_s),
        op_depth_mm=c.op_depth_mm,
        op_current_mA=c.op_current_mA,
        u_min_mA=-cfg.actuator.max_outlet_mA,
        u_max_mA=cfg.actuator.max_inlet_mA,
    )
    return LQIController(load_controller_model(c.model), **(kw | weights))


@dataclasses.dataclass(frozen=True)
class Loop:
    """The closed loop ``s(k+1) = A s(k) + b n(k)``, ``u = c_u s + d_u n`` (mA), true depth
    ``c_y s`` (mm); ``n`` the fused depth's input noise, mm."""

    A: np.ndarray
    b: np.ndarray
    c_u: np.ndarray
    d_u: float
    c_y: np.ndarray


def loop_matrices(
    ctl: LQIController,
    plant: LinearModel,
    fuser: tuple[np.ndarray, np.ndarray] | None,
    *,
    comp_delay: int = 1,
) -> Loop:
    """The linear closed loop of the module docstring (states in mm and mA), built by applying
    one tick of the linear law to each unit state."""
    b = ctl.base
    n, d, nf = b.A.shape[0], ctl.delay, 0 if fuser is None else 2
    sizes = [plant.A.shape[0], comp_delay, n, 1, d, nf]
    edges = np.cumsum([0] + sizes)
    parts = [slice(int(edges[i]), int(edges[i + 1])) for i in range(len(sizes))]
    M, Kx, Kz = b.M[:, 0], ctl.K_x / 1000.0, ctl.K_z / 1000.0  # per mm, per mm·s
    Bp, Bc, C, Cp = 1000.0 * plant.B[:, 0], 1000.0 * b.B[:, 0], b.C[0], plant.C[0]

    def tick(s: np.ndarray, noise: float) -> tuple[np.ndarray, float, float]:
        xp, ub, xe, z, past, xf = (s[p] for p in parts)
        yp = float(Cp @ xp)
        if fuser is None:
            y, xf1 = yp + noise, xf
        else:
            xm = fuser[0] @ xf
            xf1 = xm + fuser[1] * (yp + noise - xm[0])
            y = float(xf1[0])
        innov = y - (past[0] if d else float(C @ xe))
        x_hat = xe + M * innov
        past = past + float(C @ (M * innov))
        u = -float(Kx @ x_hat) - Kz * z[0]
        u_in = ub[-1] if comp_delay else u
        z1 = z[0] + ctl.ts * (y if ctl.integrate == "measured" else float(C @ x_hat))
        nxt = [
            plant.A @ xp + Bp * u_in,
            np.concatenate([[u], ub[:-1]]) if comp_delay else ub,
            b.A @ x_hat + Bc * u,
            [z1],
            np.concatenate([past[1:], [float(C @ x_hat)]]) if d else past,
            xf1,
        ]
        return np.concatenate(nxt), u, yp

    return loop_from_tick(tick, int(edges[-1]))


def loop_from_tick(
    tick: Callable[[np.ndarray, float], tuple[np.ndarray, float, float]], size: int
) -> Loop:
    """The :class:`Loop` of a linear ``tick(state, noise) → (next state, command mA, true
    depth mm)`` on ``size`` states: one tick from each unit state (no noise) gives ``A``,
    ``c_u``, ``c_y``; one from rest with unit noise gives ``b`` and ``d_u``."""
    cols = [tick(e, 0.0) for e in np.eye(size)]
    s0, u0, _ = tick(np.zeros(size), 1.0)
    return Loop(
        A=np.column_stack([c[0] for c in cols]),
        b=s0,
        c_u=np.array([c[1] for c in cols]),
        d_u=u0,
        c_y=np.array([c[2] for c in cols]),
    )


def loop_summary(loop: Loop, ts: float, noise_var_mm2: float) -> dict[str, Any]:
    """The largest pole modulus, the slowest time constant (s, None when unstable), its pole's
    period (s, None when real) and the noise-only rms of the true depth (mm) and command (mA)."""
    from scipy.linalg import solve_discrete_lyapunov

    ev = np.linalg.eigvals(loop.A)
    worst = ev[int(np.argmax(np.abs(ev)))]
    radius = float(abs(worst))
    out: dict[str, Any] = {"radius": round(radius, 6), "stable": radius < 1.0}
    out["slowest_s"] = round(-ts / math.log(radius), 3) if 0 < radius < 1 else None
    ang = abs(float(np.angle(worst)))
    out["period_s"] = round(2 * math.pi * ts / ang, 3) if ang > 1e-9 else None
    out["noise_rms_true_mm"] = out["noise_rms_mA"] = None
    if radius < 1.0:
        X = solve_discrete_lyapunov(loop.A, noise_var_mm2 * np.outer(loop.b, loop.b))
        out["noise_rms_true_mm"] = round(math.sqrt(max(0.0, loop.c_y @ X @ loop.c_y)), 4)
        u2 = loop.c_u @ X @ loop.c_u + noise_var_mm2 * loop.d_u**2
        out["noise_rms_mA"] = round(math.sqrt(max(0.0, u2)), 3)
    return out


def slowest_mode(A: np.ndarray, ts: float) -> dict[str, float | None]:
    """The slowest pole of the discrete system matrix ``A`` (period ``ts``) as a continuous
    one, ``s = ln z / ts``: natural frequency (rad/s), damping ratio, time constant (s) and
    period (s, None when real)."""
    ev = np.linalg.eigvals(A)
    z = complex(ev[int(np.argmax(np.abs(ev)))])
    s = np.log(z) / ts
    wn = abs(s)
    return {
        "natural_rad_s": round(float(wn), 4),
        "damping": round(float(-s.real / wn), 4) if wn > 0 else None,
        "time_constant_s": round(float(-1.0 / s.real), 3) if s.real < 0 else None,
        "period_s": round(float(2 * math.pi / abs(s.imag)), 3) if abs(s.imag) > 1e-12 else None,
    }


def final_offset_mm(case: Case) -> float:
    """The last offset of ``case``'s reference script, mm (0: none)."""
    steps = parse_ref_script(case.ref_script).steps
    return steps[-1][1] if steps else 0.0


def deterministic_case(
    cfg: Config, case: Case, ctl: LQIController, q_fuser: float | None
) -> dict[str, Any]:
    """The bench's metrics of ``case`` run once without noise: the real controller (limits
    included), the trajectory, the plant and the computation delay of :mod:`.closed_loop`,
    the fused depth :func:`fused_depth_filter` at ``q_fuser`` (None: the true depth)."""
    ts = cfg.central.ts_s
    plant = make_plant(case.plant)
    traj = Trajectory(v_max_mm_s=cfg.central.ref_rate_mm_s, a_max_mm_s2=cfg.central.ref_accel_mm_s2)
    script = parse_ref_script(case.ref_script)
    fuser = None if q_fuser is None else fused_depth_filter(q_fuser, ts, r_eff_mm2(ts))
    shift = case.disturbance() or (lambda t: 0.0)
    s, c_prev = plant.rest_state(), plant.rest_current_mA
    tj, st = TrajectoryState(s.depth_mm), ctl.initial_state(u0_mA=plant.rest_current_mA)
    xf = np.array([s.depth_mm, 0.0])
    lead = shift.at_s - case.move_at_s if case.shift_mm else 0.0  # the run's clock offset
    rec: dict[str, list] = {k: [] for k in ("t", "true", "plant", "u", "ref")}
    for k in range(int(round(case.duration_s / ts))):
        t = k * ts
        true = s.depth_mm + shift(lead + t)
        if fuser is None:
            y = true
        else:
            xm = fuser[0] @ xf
            xf = xm + fuser[1] * (true - xm[0])
            y = float(xf[0])
        setpoint = plant.rest_mm + script.offset_mm(t)
        tj = traj.step(tj, setpoint, ts)
        out = ctl.step(st, y, tj.r_mm)
        st = out.state
        for key, v in zip(rec, (t, true, s.depth_mm, out.u_mA, setpoint), strict=True):
            rec[key].append(v)
        s, c_prev = plant.step(s, c_prev), out.u_mA
    n = len(rec["t"])
    tr = Trace(
        t=np.array(rec["t"]),
        true_mm=np.array(rec["true"]),
        plant_mm=np.array(rec["plant"]),
        u_mA=np.array(rec["u"]),
        ref_mm=np.array(rec["ref"]),
        est_mm=np.array(rec["true"]),
        mode=("track",) * n,
        reason=("",) * n,
        beam_hold=np.zeros(n, dtype=bool),
        t_ref0=0.0,
        rest_mm=plant.rest_mm,
        limits_mm=plant.limits_mm,
        u_limits_mA=(cfg.actuator.max_outlet_mA, cfg.actuator.max_inlet_mA),
    )
    if case.shift_mm:
        direction = -math.copysign(1.0, case.shift_mm)
    else:
        direction = float(np.sign(final_offset_mm(case)))
    m = score_trace(tr, t_move=case.move_at_s, direction=direction)
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in m.items()}
