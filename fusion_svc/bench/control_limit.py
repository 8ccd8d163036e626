"""How fast any loop of two families can be on every plant at the cameras' noise.

``bench control-design``'s sweep asks which of ``lqi``'s settings meets the targets; this
asks how far the targets are from what the cameras allow, whatever the weights. Two
controller families, each on the linear closed loop of :mod:`.control_linear` (the four
plants of :data:`~.control_linear.ROBUST_PLANTS`, one period of computation delay):

``lqi``
    :class:`~fusion_svc.central.control.lqi.LQIController` over a grid wider than the sweep's
    (:data:`LQI_GRID`: ``r_u`` down to 0.001 mA⁻², the estimator's ``kf_q`` up to 1 mm² and
    its ``kf_r`` at the configured value and at the cameras' own :func:`~.control_linear.
    r_eff_mm2`).
``pid``
    a PID on the fused depth's error with a filtered derivative, its four gains optimised
    (Nelder–Mead from :data:`PID_STARTS`)::

        I(k) = I(k−1) + Ts e(k)
        D(k) = a D(k−1) + K_d (e(k) − e(k−1)) / (T_f + Ts),   a = T_f / (T_f + Ts)
        u(k) = u_op + K_p e(k) + K_i I(k) + D(k)              (e = y − r, mm; u, mA)

and each under two fused depths: ``lag-free`` (the true depth plus one white measurement per
period carrying all the two cameras tell, :func:`~.control_linear.r_eff_mm2`: the best any
fusion can give) and ``at rest`` (the ``adaptive`` fusion's filter at its quiet process noise).

What the feedback must do (:func:`needed`): after the head moves by a step of its own, bring
the error to 1/70 of it within 20 s on every plant (``gain_x0.3``'s offset) and to 1/6 within
6 s on the nominal one (the patient's move); :func:`recovery_s` measures both on the linear
loop. Per family × fused depth: the setting with the smallest worst ratio of a recovery time
to its bound (≤ 1: both met) among those whose noise-only rms on the nominal plant
(:func:`~.control_linear.loop_summary`) is at most ``noise_mm`` on the head and ``noise_mA``
on the command, with its figures. This is a search over two families, not a proof over all
controllers: a limit of what was tried, which the docs say.
"""

from __future__ import annotations

import itertools
import logging
from typing import Any

import numpy as np

from ..config import Config
from ..model import LinearModel
from .control_linear import (
    ROBUST_PLANTS,
    Loop,
    fused_depth_filter,
    loop_from_tick,
    loop_matrices,
    loop_summary,
    lqi_from_config,
    r_eff_mm2,
)
from .plants import make_plant

log = logging.getLogger(__name__)

__all__ = [
    "LQI_GRID",
    "PID_STARTS",
    "FUSED",
    "pid_loop",
    "needed",
    "recovery_s",
    "HORIZON_S",
    "lqi_limit",
    "pid_limit",
    "limit",
]

#: ``lqi``'s settings tried: r_u (mA⁻²), q_z (per (mm·s)²), kf_q (mm²); kf_r is the
#: configured value and the cameras' own per-period variance
LQI_GRID = {
    "r_u_mA2": (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001),
    "q_z_mm2s2": (0.01, 0.03, 0.1, 0.3, 1.0, 3.0),
    "kf_q_mm2": (1e-4, 1e-3, 1e-2, 1e-1, 1.0),
}
#: the PID optimisation's starting points: K_p (mA/mm), K_i (mA/(mm·s)), K_d (mA·s/mm), T_f (s)
PID_STARTS = tuple(
    itertools.product((0.3, 1.0, 3.0, 10.0), (0.1, 0.5, 2.0), (1.0, 5.0, 20.0), (0.3,))
)
#: the fused-depth models: name → the adaptive fusion's process noise (None: lag-free)
FUSED = ("lag-free", "at rest")


def pid_loop(
    plant: LinearModel,
    gains: tuple[float, float, float, float],
    ts: float,
    fuser: tuple[np.ndarray, np.ndarray] | None,
) -> Loop:
    """The PID of the module docstring closed around ``plant`` (one period of computation
    delay; the fused depth ``fuser``'s filter, None: the measurement itself), as a
    :class:`~.control_linear.Loop` (states: plant, the delayed command, I, D, e(k−1), filter)."""
    kp, ki, kd, tf = (float(g) for g in gains)
    Ap, Bp, Cp = plant.A, 1000.0 * plant.B[:, 0], plant.C[0]  # mm per mA
    n, nf = Ap.shape[0], 0 if fuser is None else 2
    size = n + 4 + nf
    a = tf / (tf + ts)

    def tick(s: np.ndarray, noise: float) -> tuple[np.ndarray, float, float]:
        xp, ub, i_prev, d_prev, e_prev = s[:n], s[n], s[n + 1], s[n + 2], s[n + 3]
        yp = float(Cp @ xp)
        if fuser is None:
            e, xf1 = yp + noise, np.zeros(0)
        else:
            xm = fuser[0] @ s[n + 4 :]
            xf1 = xm + fuser[1] * (yp + noise - xm[0])
            e = float(xf1[0])
        i1 = i_prev + ts * e
        d1 = a * d_prev + kd * (e - e_prev) / (tf + ts)
        u = kp * e + ki * i1 + d1
        nxt = np.concatenate([Ap @ xp + Bp * ub, [u, i1, d1, e], xf1])
        return nxt, u, yp

    return loop_from_tick(tick, size)


def needed() -> dict[str, dict[str, float]]:
    """What two targets ask of the feedback: ``gain_x0.3``'s offset ≤ 0.1 mm in the last 10 s
    of its 40 s run (the feed-forward brings 30 % of the 10 mm raise: 7 mm to remove in the
    20 s from the move to the window; on every plant) and the patient's 3 mm move into
    ±0.5 mm within 6 s (nominal). Judged on :func:`recovery_s` from a step of the head's own
    (for ``gain_x0.3`` an approximation: there the error builds up along the move)."""
    return {
        "gain_x0.3": {"error_mm": 7.0, "to_mm": 0.1, "within_s": 20.0},
        "patient_shift": {"error_mm": 3.0, "to_mm": 0.5, "within_s": 6.0},
    }


def _fuser(cfg: Config, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    ts = cfg.central.ts_s
    return (
        None
        if name == "lag-free"
        else fused_depth_filter(cfg.central.fusion_q_quiet, ts, r_eff_mm2(ts))
    )


#: s, how long :func:`recovery_s` follows a step
HORIZON_S = 300.0


def recovery_s(loop: Loop, ts: float, frac: float, horizon_s: float = HORIZON_S) -> float:
    """After the head moves by itself by a step (the fused and the true depth alike, as on
    ``patient_shift``), the last time its error is outside ``frac`` of the step, s
    (``horizon_s``: still outside at the horizon).

    From the closed form ``s(k) = Σ_{j<k} A^j b = V diag((1 − λ^k)/(1 − λ)) V⁻¹ b`` (the
    eigen-decomposition of ``A``), every step at once."""
    k = np.arange(int(horizon_s / ts) + 1)
    lam, V = np.linalg.eig(loop.A)
    w = np.linalg.solve(V, loop.b.astype(complex))
    c = loop.c_y @ V  # the true depth's share of each mode
    one = np.abs(1.0 - lam) < 1e-12  # a mode at 1 (an integrator no feedback reaches): Σ = k
    den = np.where(one, 1.0, 1.0 - lam)[:, None]
    geo = np.where(one[:, None], k[None, :], (1.0 - lam[:, None] ** k[None, :]) / den)
    err = np.abs(np.real((c * w) @ geo) + 1.0)
    outside = np.nonzero(err > frac)[0]
    return round(float(outside[-1] + 1) * ts, 3) if outside.size else 0.0


def _judge(
    loops: dict[str, Loop], ts: float, r: float, need: dict[str, Any]
) -> dict[str, Any] | None:
    """Per plant: the slowest time constant and the recovery times the targets need
    (``need``: :func:`needed`); the nominal loop's noise; None if any plant is unstable.
    ``worst`` is the largest ratio of a recovery time to its bound (≤ 1: both met)."""
    per, noise, worst = {}, None, 0.0
    for p, lp in loops.items():
        s = loop_summary(lp, ts, r)
        if not s["stable"]:
            return None
        g = need["gain_x0.3"]
        rec = {
            "slowest_s": s["slowest_s"],
            "offset_s": recovery_s(lp, ts, g["to_mm"] / g["error_mm"]),
        }
        worst = max(worst, rec["offset_s"] / g["within_s"])
        if p == "nominal":
            noise = (s["noise_rms_true_mm"], s["noise_rms_mA"])
            sh = need["patient_shift"]
            rec["shift_s"] = recovery_s(lp, ts, sh["to_mm"] / sh["error_mm"])
            worst = max(worst, rec["shift_s"] / sh["within_s"])
        per[p] = rec
    return {"worst": round(worst, 4), "per_plant": per, "noise": noise}


def lqi_limit(cfg: Config, fused: str, *, noise_mm: float, noise_mA: float) -> dict[str, Any]:
    """The best of :data:`LQI_GRID` (× kf_r) under ``fused``: see the module docstring."""
    ts, r = cfg.central.ts_s, r_eff_mm2(cfg.central.ts_s)
    models = {p: make_plant(p).model for p in ROBUST_PLANTS}
    fuser = _fuser(cfg, fused)
    need = needed()
    best: dict[str, Any] | None = None
    tried = 0
    for r_u, q_z, kf_q in itertools.product(*LQI_GRID.values()):
        for kf_r in (cfg.central.lqi_kf_r_mm2, round(r, 4)):
            tried += 1
            w = {"r_u_mA2": r_u, "q_z_mm2s2": q_z, "kf_q": kf_q * 1e-6, "kf_r": kf_r * 1e-6}
            ctl = lqi_from_config(cfg, **w)
            j = _judge({p: loop_matrices(ctl, m, fuser) for p, m in models.items()}, ts, r, need)
            if j is None or j["noise"][0] > noise_mm or j["noise"][1] > noise_mA:
                continue
            if best is None or j["worst"] < best["worst"]:
                params = {"r_u_mA2": r_u, "q_z_mm2s2": q_z, "kf_q_mm2": kf_q, "kf_r_mm2": kf_r}
                best = j | {"params": params}
    return _row("lqi", fused, best, tried)


def pid_limit(cfg: Config, fused: str, *, noise_mm: float, noise_mA: float) -> dict[str, Any]:
    """The best PID under ``fused`` (Nelder–Mead on log-gains from each of
    :data:`PID_STARTS`; the noise bounds as penalties, judged exactly at the end)."""
    from scipy.optimize import minimize

    ts, r = cfg.central.ts_s, r_eff_mm2(cfg.central.ts_s)
    models = {p: make_plant(p).model for p in ROBUST_PLANTS}
    fuser = _fuser(cfg, fused)
    need = needed()

    def judge(x: np.ndarray) -> dict[str, Any] | None:
        g = tuple(float(v) for v in np.exp(x))
        loops = {p: pid_loop(m, g, ts, fuser) for p, m in models.items()}  # type: ignore[arg-type]
        return _judge(loops, ts, r, need)

    def cost(x: np.ndarray) -> float:
        j = judge(x)
        if j is None:
            return 1e6
        ny, nu = j["noise"]
        return j["worst"] + 100.0 * max(0.0, ny - noise_mm) + max(0.0, nu - noise_mA)

    best: dict[str, Any] | None = None
    for start in PID_STARTS:
        res = minimize(cost, np.log(start), method="Nelder-Mead", options={"maxiter": 600})
        j = judge(res.x)
        if j is None or j["noise"][0] > noise_mm * 1.001 or j["noise"][1] > noise_mA * 1.001:
            continue
        if best is None or j["worst"] < best["worst"]:
            kp, ki, kd, tf = (round(float(v), 4) for v in np.exp(res.x))
            best = j | {
                "params": {"K_p_mA_mm": kp, "K_i_mA_mm_s": ki, "K_d_mA_s_mm": kd, "T_f_s": tf}
            }
    return _row("pid", fused, best, len(PID_STARTS))


def _row(family: str, fused: str, best: dict[str, Any] | None, tried: int) -> dict[str, Any]:
    row: dict[str, Any] = {
        "family": family,
        "fused": fused,
        "tried": tried,
        "found": best is not None,
    }
    if best is not None:
        row |= {
            "worst_ratio": best["worst"],
            "per_plant": best["per_plant"],
            "noise_rms_true_mm": best["noise"][0],
            "noise_rms_mA": best["noise"][1],
            "params": best["params"],
        }
    return row


def limit(
    cfg: Config, *, bounds: tuple[tuple[float, float], ...] = ((0.3, 20.0),)
) -> dict[str, Any]:
    """Every family × fused depth (module docstring) under each of ``bounds`` (head mm,
    command mA: a trade-off of noise against speed when several), and what the targets
    need. Each row carries its ``noise_bound``."""
    rows = []
    for mm, ma in bounds:
        for f in (lqi_limit, pid_limit):
            for fused in FUSED:
                row = f(cfg, fused, noise_mm=mm, noise_mA=ma) | {"noise_bound": [mm, ma]}
                log.info(
                    "control-design: limit %s, %s, noise ≤ %g mm / %g mA: worst ratio %s",
                    row["family"],
                    fused,
                    mm,
                    ma,
                    row.get("worst_ratio", "none found"),
                )
                rows.append(row)
    return {
        "bounds": [list(b) for b in bounds],
        "r_eff_mm2": round(r_eff_mm2(cfg.central.ts_s), 4),
        "needed": needed(),
        "rows": rows,
    }
