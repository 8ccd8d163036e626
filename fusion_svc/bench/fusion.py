"""``fusion-svc bench fusion --json OUT``: every fusion method on the same simulated runs.

The simulated runs (the two trackers, the scenarios: ``static``, ``raise``, ``step``, ``drift``,
``dropout``, ``bias`` and ``matched``) are :mod:`fusion_svc.bench.scenarios`. Central's own tick
(:class:`~fusion_svc.central.core.CentralCore`, built by
:func:`~fusion_svc.bench.scoring.bench_core`) runs on a simulated clock every 0.048 s: frames that
have arrived are fed to it, the sensor health (0.5 s timeout) picks the healthy sensors, the
disagreement test and the shifted camera the trusted ones, and the method fuses them at the tick.
The first 3 s (filter start-up) are not scored. In ``matched`` the filters' model is right; with
the real cameras' noise the trackers' declared ``R`` overstates it several times, so every track
method's NEES is far below 2 whatever the fusion does.

Every scenario is run ``mc_runs`` times (ticks pooled: a single 30 s run of the slow
``adaptive`` filter holds too few independent NEES values to tell 90 % from 95 %).
Per method and scenario: ``rmse_mm`` of the fused depth against truth, ``nees_mean``,
``nees_in_bounds`` (fraction of ticks with the 2-dof NEES inside the two-sided 95 % χ² bounds
[0.0506, 7.38]; ``nees_below`` / ``nees_above``: the fractions outside, too cautious / too
sure), ``rmse_ratio_vs_centralized``; beside them ``fused_std_mm`` (std of the
fused-depth error, per run, rms over runs) and ``max_step_mm`` (largest tick-to-tick jump of
the fused-depth error).
Central's disagreement test (:class:`~fusion_svc.central.gate.cusum.CusumDisagreement`)
runs in the tick, and a camera it names as shifted leaves the fusion until the cameras agree,
for every method alike.
``disagreement`` compares the disagreement tests and gives the information limit
(:mod:`fusion_svc.bench.disagreement`).
``static_truth_nees`` (:func:`static_truth_nees`): the NEES any steady-state
constant-velocity filter can reach on a head that does not move, whatever its ``q``.
``command_model`` (:func:`command_model_check`): whether the published model, fed the
real runs' command, predicts the real head's motion. ``recorded`` (``--recording FILE``):
every method on a recording of a simulated run, the real trackers in the loop
(:mod:`fusion_svc.bench.recorded`). ``recorded_noise``: a head at rest seen through the real
cameras' recorded static-target errors, which are not white
(:mod:`fusion_svc.bench.recorded_noise`). ``real_data`` replays
``../shared/data/srs2015/sensor_logs/tracks`` (see :func:`replay_real_tracks`).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from .. import motion
from ..central.fusion import DEFAULT_METHOD, METHODS, ImmParams
from .disagreement import disagreement_stats
from .recorded import recorded_run, score_recording
from .recorded_noise import SRS2015, recorded_noise_bench
from .results import add_page_arguments, fusion_markdown, page_only, positive_int, write_page
from .scenarios import (
    NOISE_VAR,
    R_FILTER,
    SCENARIOS,
    TS,
    Q,
    Scenario,
    matched_scenario,
    simulate_frames,
)
from .scoring import NEES_BOUNDS, WARMUP_S, score_runs

__all__ = [
    "static_truth_nees",
    "run_bench",
    "replay_real_tracks",
    "command_model_check",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

DEFAULT_TRACKS = SRS2015 / "sensor_logs" / "tracks"


def run_bench(
    *,
    seed: int = 2015,
    scenarios: tuple[Scenario, ...] = SCENARIOS,
    matched: bool = True,
    disagreement_runs: int = 20,
    quiet_s: float = 600.0,
    quiet_runs: int = 4,
    mc_runs: int = 24,
) -> dict[str, Any]:
    """All methods × ``scenarios`` (+ ``matched``), each over ``mc_runs`` seeds; the JSON
    document of the issue (plus the extras of the module docstring)."""
    doc: dict[str, Any] = {
        "scenarios": {},
        "default": DEFAULT_METHOD,
        "settings": {
            "sigma_a2": Q,
            "R_filter_mm2": R_FILTER,
            "noise_var_mm2": NOISE_VAR,
            "ts_s": TS,
            "warmup_s": WARMUP_S,
            "seed": seed,
            "mc_runs": mc_runs,
            "nees_bounds": list(NEES_BOUNDS),
        },
    }
    runs = scenarios + ((matched_scenario(seed + 99),) if matched else ())
    for k, sc in enumerate(runs):
        batch = []
        for r in range(mc_runs):
            sc_r = matched_scenario(seed + 99 + 7919 * r) if sc.name == "matched" and r else sc
            batch.append((sc_r, simulate_frames(sc_r, seed=seed + k + 7919 * r)))
        res = {m: score_runs(m, batch) for m in METHODS}
        ref = res["centralized"]["rmse_mm"]
        doc["scenarios"][sc.name] = {
            m: {
                key: round(v, 5)
                for key, v in (r | {"rmse_ratio_vs_centralized": r["rmse_mm"] / ref}).items()
            }
            for m, r in res.items()
        }
        log.info("bench fusion: %s done", sc.name)
    doc["static_truth_nees"] = [static_truth_nees(q) for q in (0.02, 1.0, 30.0)]
    doc["disagreement"] = disagreement_stats(
        seed=seed, runs=disagreement_runs, quiet_s=quiet_s, quiet_runs=quiet_runs, mc_runs=mc_runs
    )
    return doc


def static_truth_nees(
    q: float, *, R: float = 7.6, dt: float = 1 / 60, seed: int = 0
) -> dict[str, float]:
    """What a constant-velocity Kalman filter (CWNA density ``q`` mm²/s³, measurement variance
    ``R`` mm² every ``dt`` s: the two cameras' real noise together) claims and achieves at
    steady state on a head that does not move at all.

    Its covariance ``P`` assumes motion; its actual error covariance ``Π`` (no process noise)
    is smaller: ``Π = (I − KH) F Π Fᵀ (I − KH)ᵀ + K R Kᵀ``. Returns the two position and rate
    variances, ``nees_mean = tr(P⁻¹ Π)`` (2 for a consistent filter) and the fraction of
    ticks whose NEES falls inside the 95 % bounds (Monte Carlo over e ~ 𝒩(0, Π)).
    """
    from ..central.fusion.noise import cwna_noise

    F, Q = motion.transition(dt), cwna_noise(dt, q)
    H = np.array([[1.0, 0.0]])
    P = np.diag([R, 100.0])
    Pi = P.copy()
    for _ in range(20000):
        Pp = F @ P @ F.T + Q
        K = Pp[:, :1] / (Pp[0, 0] + R)
        A = np.eye(2) - K @ H
        P = A @ Pp
        Pi = A @ F @ Pi @ F.T @ A.T + R * (K @ K.T)
    e = np.random.default_rng(seed).multivariate_normal(np.zeros(2), Pi, size=200_000)
    nees = np.einsum("ij,ij->i", e @ np.linalg.inv(P), e)
    return {
        "q": q,
        "P_dd": float(P[0, 0]),
        "actual_dd": float(Pi[0, 0]),
        "P_vv": float(P[1, 1]),
        "actual_vv": float(Pi[1, 1]),
        "nees_mean": float(np.trace(np.linalg.solve(P, Pi))),
        "nees_in_bounds": float(np.mean((nees >= NEES_BOUNDS[0]) & (nees <= NEES_BOUNDS[1]))),
        "nees_below": float(np.mean(nees < NEES_BOUNDS[0])),
    }


def _steady_state(R: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state a-posteriori covariance and gain of the trackers' filter at period dt."""
    P = np.diag([R, 1000.0])
    for _ in range(2000):
        P = motion.predict(np.zeros(2), P, dt, Q)[1]
        K = P[:, 0] / (P[0, 0] + R)
        P = P - np.outer(K, P[0, :])
    return 0.5 * (P + P.T), K


def replay_real_tracks(path: Path, *, dt: float = 1 / 30) -> dict[str, Any] | None:
    """Fuse the real runs' logged local tracks (positions only) with each track method.

    No covariances, rates or timestamps were logged; each local track gets its filter's
    steady-state covariance at period ``dt`` (R = 70 mm² Xbox, 60 mm² v2, σ_a² = 2000), the
    cross-covariance is the synchronous recursion's steady state, and the velocity difference
    of the two tracks is taken as 0. ``centralized`` needs the raw measurements: not possible.
    Returns None when the folder is absent.
    """
    from ..central.fusion.bar_shalom_campo import bsc_fuse
    from ..central.fusion.ci import ci_fuse
    from ..central.fusion.crosscov import propagate, update_left, update_right

    if not path.is_dir():
        return None
    P1, K1 = _steady_state(R_FILTER["xbox360"], dt)
    P2, K2 = _steady_state(R_FILTER["kinect_v2"], dt)
    P12 = np.zeros((2, 2))
    for _ in range(2000):
        P12 = update_right(update_left(propagate(P12, dt, Q), K1), K2)
    out: dict[str, Any] = {
        "assumed_dt_s": dt,
        "local_var_mm2": {"xbox360": float(P1[0, 0]), "kinect_v2": float(P2[0, 0])},
        "cross_cov_mm2": float(P12[0, 0]),
        "runs": {},
    }
    for run_name in ("runA", "runB", "runC"):
        files = [path / f"{run_name}_{k}_mm.csv" for k in ("xbox_kf", "v2_kf", "fused")]
        if not all(f.is_file() for f in files):
            continue
        xb, v2, fu = (np.loadtxt(f) for f in files)
        n = min(len(xb), len(v2), len(fu))
        xb, v2, fu = xb[:n], v2[:n], fu[:n]
        # the original system's weight on v2: least squares of fused − xbox on v2 − xbox
        dv = v2 - xb
        w_logged = float(np.dot(dv, fu - xb) / np.dot(dv, dv))
        row: dict[str, Any] = {
            "rows": n,
            "logged_fused_weight_on_v2": round(w_logged, 4),
            "std_mm": {
                "xbox360": float(np.std(xb)),
                "kinect_v2": float(np.std(v2)),
                "logged_fused": float(np.std(fu)),
            },
        }
        zero = np.zeros(2)
        for method, fuse in (
            ("naive", lambda a, b: bsc_fuse(a, P1, b, P2, np.zeros((2, 2)))),
            ("bar-shalom-campo", lambda a, b: bsc_fuse(a, P1, b, P2, P12)),
            ("ci", lambda a, b: ci_fuse(a, P1, b, P2)[:2]),
        ):
            fused = np.array(
                [fuse(zero + [a, 0], zero + [b, 0])[0][0] for a, b in zip(xb, v2, strict=True)]
            )
            var = float(fuse(np.array([0.0, 0]), np.array([0.0, 0]))[1][0, 0])
            row[method] = {
                "fused_var_mm2": var,
                "rms_diff_vs_logged_fused_mm": float(np.sqrt(np.mean((fused - fu) ** 2))),
                "mean_mm": float(np.mean(fused)),
            }
        row["centralized"] = row["adaptive"] = "n/a: no raw measurements were logged"
        out["runs"][run_name] = row
    return out


#: real identification runs: (input file, output file, first sample judged); fgwn is judged on
#: its last 40 % (the 60:40 split of the data README), the sawtooth runs whole
IDENT_RUNS = {
    "fgwn": ("fgwn_input_mA.csv", "fgwn_output_fused_mm.csv", 0.6),
    "sawtooth": ("sawtooth_input_mA.csv", "sawtooth_output_mm.csv", 0.0),
    "sawtooth_val": ("sawtooth_val_input_mA.csv", "sawtooth_val_output_fused_mm.csv", 0.0),
}


def command_model_check(ident: Path) -> dict[str, Any] | None:
    """Would the controller's command, through the published model, predict the head's motion?
    :func:`~fusion_svc.sysid.metrics.motion_agreement` on the real identification runs of
    ``ident`` (the sawtooth runs' period is not stated; the model's 0.048 s is assumed).
    None when the folder is absent."""
    from ..model import PUBLISHED
    from ..sysid.data import read_column
    from ..sysid.metrics import motion_agreement

    if not ident.is_dir():
        return None
    out: dict[str, Any] = {"model": "published", "runs": {}}
    for name, (uf, yf, frac) in IDENT_RUNS.items():
        if not ((ident / uf).is_file() and (ident / yf).is_file()):
            continue
        u, y = read_column(ident / uf), read_column(ident / yf)
        n = min(u.size, y.size)
        rows = motion_agreement(PUBLISHED, u[:n], y[:n], start=int(frac * n))
        out["runs"][name] = [{k: round(v, 4) for k, v in r.items()} for r in rows]
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_page_arguments(p, "docs/results/fusion.md")
    p.add_argument("--seed", type=int, default=2015, help="random seed (default 2015)")
    p.add_argument(
        "--mc-runs",
        type=positive_int,
        default=24,
        metavar="N",
        help="Monte-Carlo runs per scenario (default 24; the whole bench takes several "
        "minutes; fewer runs leave the NEES fractions of the slow adaptive "
        "filter visibly noisy)",
    )
    p.add_argument(
        "--bias-runs",
        type=_bias_runs_arg,
        default=20,
        metavar="N",
        help="runs of a 5 mm bias per camera in the disagreement section (default "
        "20, ≤ 500; each one is run by every test and trade-off setting)",
    )
    p.add_argument(
        "--recording",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="also score every method on this recording of a simulated run (e.g. "
        "a demo's run.msgpack: the real trackers in the loop); repeatable",
    )
    p.add_argument(
        "--ident",
        type=Path,
        default=DEFAULT_TRACKS.parents[1] / "ident",
        help="folder of the real identification runs (default: ../shared/data/"
        "srs2015/ident; skipped when absent)",
    )
    p.add_argument(
        "--static",
        type=Path,
        default=DEFAULT_TRACKS.parent / "static",
        help="folder of the real cameras' static-target logs (default: ../shared/"
        "data/srs2015/sensor_logs/static; skipped when absent)",
    )
    p.add_argument(
        "--tracks",
        type=Path,
        default=DEFAULT_TRACKS,
        help="folder of the real runs' tracks (default: ../shared/data/srs2015/"
        "sensor_logs/tracks; skipped when absent)",
    )


def _bias_runs_arg(text: str) -> int:
    n = positive_int(text)
    if n > 500:  # the seed layout keeps 500 runs per camera apart
        raise argparse.ArgumentTypeError(f"expected at most 500 runs per camera, found {n}")
    return n


def run(args: argparse.Namespace) -> int:
    if page_only(args, fusion_markdown, bench="fusion"):
        log.info("wrote %s", args.markdown)
        return 0
    for path in args.recording:  # a bad file fails now, not after minutes of bench
        recorded_run(path)
    doc = run_bench(seed=args.seed, mc_runs=args.mc_runs, disagreement_runs=args.bias_runs)
    noise = recorded_noise_bench(Path(args.static), seed=args.seed)
    doc["recorded_noise"] = noise if noise is not None else f"skipped: {args.static} not found"
    if args.recording:
        # with the real logs: also adaptive with their fitted slow errors as states
        plus = (
            {}
            if noise is None
            else {
                "adaptive+": (
                    "adaptive",
                    ImmParams(slow=tuple(tuple(row) for row in noise["adaptive+_slow"])),
                )
            }
        )
        # from 30 s: three time constants of the sim cameras' common warm-up drift
        # (sim.warmup_tau_s = 10 s), which no fusion can see
        doc["recorded"] = [
            {
                "all": score_recording(p, variants=plus),
                "from_30_s": score_recording(p, skip_s=30.0, variants=plus),
            }
            for p in args.recording
        ]
    real = replay_real_tracks(Path(args.tracks))
    doc["real_data"] = real if real is not None else f"skipped: {args.tracks} not found"
    cmd = command_model_check(Path(args.ident))
    doc["command_model"] = cmd if cmd is not None else f"skipped: {args.ident} not found"
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if args.markdown is not None:
        write_page(fusion_markdown(doc, source=str(args.json)), args.markdown)
        log.info("wrote %s", args.markdown)
    for name, row in doc["scenarios"].items():
        log.info(
            "%-8s %s",
            name,
            "  ".join(
                f"{m} {r['rmse_mm']:.3f} mm ×{r['rmse_ratio_vs_centralized']:.3f} "
                f"NEES {r['nees_mean']:.2f}/{r['nees_in_bounds']:.2f}"
                for m, r in row.items()
            ),
        )
    log.info("wrote %s", args.json)
    return 0
