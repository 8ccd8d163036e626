"""``recorded_noise`` of ``fusion-svc bench fusion``: a head at rest seen through the real
cameras' recorded errors instead of the simulator's white noise.

The simulated cameras add white noise of the real cameras' static-target variance. The real
static-target logs (``../shared/data/srs2015/sensor_logs/static``: raw face depth, Xbox
4489 samples at 860 mm, v2 1063 samples at 651 mm) have that variance but stay correlated for
seconds (:mod:`fusion_svc.sysid.camera_noise`), so every figure measured on the simulator
that rests on averaging, the fused std and the NEES at rest above all, is optimistic for the
real cameras. This section measures by how much, on the bench's own trackers and central tick
(:func:`~fusion_svc.bench.scoring.score_runs`): the ``static`` scenario (head at 700 mm, 30 s,
scored from 3 s) with each camera's errors taken in order from its log (about its mean; the
Xbox's scaled to 700 mm, :func:`~fusion_svc.sysid.camera_noise.load_static_noise`).

Beside every method with its default settings, ``adaptive+``: ``adaptive`` with the slow part
of the two logs' fitted error models as states (:mod:`fusion_svc.central.fusion.slow`, the
values of ``config/testbed.toml``), and the same two on the simulator's white noise
(``white``, the bench's ``static`` runs): what modelling the slow errors costs where there
are none.

Pairings: ``xbox_recorded`` (Xbox log, v2 white), ``v2_recorded`` (v2 log, Xbox white),
``both_recorded``. The Xbox log gives four disjoint 1000-sample (33 s) stretches; the v2 log
only one, which every run of a pairing with ``v2_recorded`` reuses (with different jitter and
white noise of the other camera): those figures rest on one 35 s recording. Beside the
fusion figures, the disagreement test's flags (rising edges of the beam hold it would raise)
per minute, the fitted error models of the two logs, ``oracle``: the best a test that
knows the true depth can do against a 5 mm bias under each fitted model
(:func:`~fusion_svc.bench.disagreement.oracle_bound` with ``slow``), and
``disagreement_fitted``: central's CUSUM tests and the window test on errors drawn from the
fitted models, long enough to count false holds and bias delays
(:func:`disagreement_on_fitted_noise`), and ``fusion_fitted``: the bench's scenarios on such
errors, central's default against the testbed profile (:func:`fusion_on_fitted_noise`).

The logs have no timestamps (the trackers ran at "roughly 15–30 Hz"); the samples are played
at the simulated cameras' 30 Hz. Whether the static target itself was perfectly still is not
recorded; a motion of the target would be common to both cameras, and these logs are of
separate sessions, so they cannot tell.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..central.fusion import METHODS, ImmParams
from ..central.gate.cusum import CusumDisagreement
from ..central.gate.window import WindowDisagreement
from ..sysid.camera_noise import (
    STATIC_LOGS,
    WhiteGM,
    block_variance,
    fit_white_gm,
    load_static_noise,
    tracker_accepted,
)
from .disagreement import BIAS_MM, flag_episodes, flag_times, gauss_markov, oracle_bound, score_test
from .scenarios import NOISE_VAR, R_FILTER, SCENARIOS, Scenario, simulate_frames, static_truth
from .scoring import score_runs

__all__ = ["SRS2015", "DEFAULT_STATIC", "PAIRINGS", "recorded_noise_runs", "recorded_noise_bench"]

log = logging.getLogger(__name__)

#: the real testbed's recordings, read in place beside a checkout (absent: skipped)
SRS2015 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "srs2015"
DEFAULT_STATIC = SRS2015 / "sensor_logs" / "static"
PAIRINGS = {
    "xbox_recorded": ("xbox360",),
    "v2_recorded": ("kinect_v2",),
    "both_recorded": ("xbox360", "kinect_v2"),
}
_STRETCH = 1000  # samples per run: 33 s at 30 Hz, more than a 30 s run uses
_STATIC = next(sc for sc in SCENARIOS if sc.name == "static")
#: the settings of the oracle bound on each log's fitted error model: the slow part takes
#: thresholds and windows well beyond the white-noise ones to reach a false alarm an hour
ORACLE = {
    "hs": (10.0, 14.0, 20.0, 30.0),
    "window_s": (0.5, 1.0, 2.0, 5.0, 10.0),
    "levels_mm": (3.5, 4.0, 4.5),
    "after_s": 30.0,
}


def slow_state(sensor: str, fit: WhiteGM) -> tuple[str, float, float] | None:
    """``(sensor, var mm², tau s)`` of a fit's slow part as the slow-error fuser takes it
    (rounded as ``config/testbed.toml`` holds it), or None for a log with no slow part."""
    if round(fit.slow_var, 2) <= 0.01 * fit.white_var:
        return None
    return sensor, round(fit.slow_var, 2), round(fit.tau_s, 2)


def recorded_noise_runs(folder: Path, pairing: str, *, seed: int) -> list[tuple[Any, list]]:
    """The ``(scenario, frames)`` runs of one pairing (see the module docstring)."""
    logs = {s: load_static_noise(folder, s) for s in PAIRINGS[pairing]}
    # as many runs as the Xbox log has stretches, in every pairing
    xbox = logs["xbox360"] if "xbox360" in logs else load_static_noise(folder, "xbox360")
    n_runs = len(xbox) // _STRETCH
    runs = []
    for r in range(n_runs):
        seqs = {
            s: (x[r * _STRETCH : (r + 1) * _STRETCH] if s == "xbox360" else x)
            for s, x in logs.items()
        }
        runs.append((_STATIC, simulate_frames(_STATIC, seed=seed + 7919 * r, noise_seq=seqs)))
    return runs


def _flags_per_min(runs: list[tuple[Any, list]]) -> tuple[float, int]:
    """Episodes of the disagreement flag (central's test, run as central runs it), per
    minute of the runs."""
    flags, minutes = 0, 0.0
    for sc, frames in runs:
        e, m = flag_episodes(flag_times(sc, frames, CusumDisagreement()), 0.0)
        flags, minutes = flags + e, minutes + m
    return flags / minutes, flags


def recorded_noise_bench(
    folder: Path = DEFAULT_STATIC,
    *,
    seed: int = 2015,
    methods: tuple[str, ...] = METHODS,
    white_runs: int = 24,
    fitted_runs: int = 20,
) -> dict[str, Any] | None:
    """The section's JSON (module docstring); None when ``folder`` or a log is absent."""
    if not all((Path(folder) / f).is_file() for f in STATIC_LOGS.values()):
        return None
    out: dict[str, Any] = {"logs": {}, "pairings": {}, "white_var_mm2": NOISE_VAR, "oracle": {}}
    fits: dict[str, WhiteGM] = {}
    for s in STATIC_LOGS:
        x = load_static_noise(folder, s)
        fit = fits[s] = fit_white_gm(tracker_accepted(x, R_FILTER[s]))  # what trackers pass
        if slow_state(s, fit):
            out["oracle"][s] = oracle_bound(
                fit.white_var + fit.slow_var, seed=seed, slow=(fit.slow_var, fit.tau_s), **ORACLE
            )
        out["logs"][s] = {
            "samples": int(x.size),
            "var_mm2": round(float(x.var()), 3),
            "block_var_mm2": {
                n: {"measured": round(v, 3), "if_white": round(float(x.var()) / n, 3)}
                for n, _, v in block_variance(x)
            },
            "fit": {
                "white_var_mm2": round(fit.white_var, 3),
                "slow_var_mm2": round(fit.slow_var, 3),
                "tau_s": round(fit.tau_s, 3),
                "tau_resolved": fit.tau_resolved,
                "rel_rms": round(fit.rel_rms, 4),
                "dt_s_assumed": round(fit.dt_s, 5),
            },
        }
    slow = [row for s, f in fits.items() if (row := slow_state(s, f))]
    plus = ImmParams(slow=tuple(slow))
    out["adaptive+_slow"] = [list(row) for row in slow]

    def scored(runs: list, ms: tuple[str, ...]) -> dict[str, Any]:
        row: dict[str, Any] = {"runs": len(runs)}
        for m in ms:
            row[m] = {k: round(v, 4) for k, v in score_runs(m, runs).items()}
        row["adaptive+"] = {
            k: round(v, 4) for k, v in score_runs("adaptive", runs, params=plus).items()
        }
        rate, n = _flags_per_min(runs)
        row["disagreement_flags"] = n
        row["disagreement_flags_per_min"] = round(rate, 3)
        return row

    for name in PAIRINGS:
        out["pairings"][name] = scored(recorded_noise_runs(folder, name, seed=seed), methods)
        log.info("bench fusion: recorded noise, %s done", name)
    white = [(_STATIC, simulate_frames(_STATIC, seed=seed + 7919 * r)) for r in range(white_runs)]
    out["white"] = scored(white, ("adaptive",))
    if fitted_runs:
        out["disagreement_fitted"] = disagreement_on_fitted_noise(fits, seed=seed, runs=fitted_runs)
        out["fusion_fitted"] = fusion_on_fitted_noise(fits, seed=seed)
    return out


#: the disagreement tests compared on the fitted error models, central's default and the
#: window test of ``config/testbed.toml`` with two variants: name → (factory, s from the start
#: before false holds count: the window tests hold the beam until their window is full)
FITTED_TESTS = {
    "cusum+cross": (CusumDisagreement, 0.0),
    "window 10 s / 4 mm": (lambda: WindowDisagreement(window_s=10.0, level_mm=4.0), 10.0),
    "window 10 s / 4.5 mm": (lambda: WindowDisagreement(window_s=10.0, level_mm=4.5), 10.0),
    "window 5 s / 4 mm": (lambda: WindowDisagreement(window_s=5.0, level_mm=4.0), 5.0),
}
_FIT_BIAS_AT_S, _FIT_BIAS_RUN_S = 20.0, 45.0


def _fitted_noise(fit: WhiteGM, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` errors (one per 1/30 s frame) drawn from a fitted white + Gauss–Markov model."""
    slow = gauss_markov(rng, fit.slow_var, math.exp(-fit.dt_s / fit.tau_s))((1, n))[0]
    return slow + math.sqrt(fit.white_var) * rng.standard_normal(n)


def _fitted_frames(sc: Scenario, fits: dict[str, WhiteGM], *, seed: int, k: int) -> list:
    """Run ``k`` of ``sc`` with both cameras' errors drawn from their fitted models."""
    rng = np.random.default_rng([seed, 77, k])
    n = int(sc.duration_s * 33) + 100  # frames at up to 33 Hz, and a margin
    return simulate_frames(
        sc, seed=seed + 9000 + k, noise_seq={s: _fitted_noise(f, n, rng) for s, f in fits.items()}
    )


def fusion_on_fitted_noise(fits: dict[str, WhiteGM], *, seed: int, runs: int = 8) -> dict[str, Any]:
    """The bench's scenarios (but ``drift``) with both cameras' errors drawn from their fitted
    models, ``runs`` each: ``centralized`` and ``adaptive`` as central runs by default (the
    CUSUM tests gating the cameras), and ``testbed``: ``adaptive`` with the slow errors as
    states, gated by the window test, as ``config/testbed.toml`` runs it. Per scenario the
    metrics of :func:`~fusion_svc.bench.scoring.score_runs` (``max_step_mm``: the largest
    tick-to-tick jump of the fused error, for the dropout and the bias)."""
    plus = ImmParams(slow=tuple(row for s, f in fits.items() if (row := slow_state(s, f))))
    out: dict[str, Any] = {"runs": runs}
    for i, sc in enumerate(x for x in SCENARIOS if x.name != "drift"):
        batch = [
            (sc, _fitted_frames(sc, fits, seed=seed, k=20000 + 100 * i + r)) for r in range(runs)
        ]
        row = {m: score_runs(m, batch) for m in ("centralized", "adaptive")}
        row["testbed"] = score_runs("adaptive", batch, params=plus, test=WindowDisagreement)
        out[sc.name] = {m: {k: round(v, 4) for k, v in r.items()} for m, r in row.items()}
        log.info("bench fusion: fusion on the fitted noise, %s done", sc.name)
    return out


def disagreement_on_fitted_noise(
    fits: dict[str, WhiteGM],
    *,
    seed: int,
    runs: int = 20,
    quiet_s: float = 300.0,
    quiet_runs: int = 24,
) -> dict[str, Any]:
    """The tests of :data:`FITTED_TESTS` with both cameras' errors drawn from their fitted
    models: ``runs`` 5 mm bias runs per camera (the bias from 20 s of 45, so that a 10 s window
    is full before it), ``quiet_runs`` head-at-rest runs of ``quiet_s`` (2 h by default: a
    rate of false holds an hour needs hours), and 4 runs each of the commanded raise and the
    2 s step. Per test: the delays and false episodes of
    :func:`~fusion_svc.bench.disagreement.score_test`."""

    def frames(sc, k: int) -> list:
        return _fitted_frames(sc, fits, seed=seed, k=k)

    bias_runs, k = {}, 0
    for sensor in fits:
        bias_runs[sensor] = []
        for r in range(runs):
            b = BIAS_MM if r % 2 == 0 else -BIAS_MM
            sc = Scenario(
                "bias", static_truth, duration_s=_FIT_BIAS_RUN_S, bias=(sensor, _FIT_BIAS_AT_S, b)
            )
            bias_runs[sensor].append((sc, frames(sc, k)))
            k += 1
    quiet_sc = Scenario("static", static_truth, duration_s=quiet_s)
    quiet = [(quiet_sc, frames(quiet_sc, 5000 + r)) for r in range(quiet_runs)]
    moves = [sc for sc in SCENARIOS if sc.name in ("raise", "step")]
    motion = [(sc, frames(sc, 6000 + 10 * i + r)) for i, sc in enumerate(moves) for r in range(4)]
    out: dict[str, Any] = {
        "bias_mm": BIAS_MM,
        "bias_at_s": _FIT_BIAS_AT_S,
        "runs_per_camera": runs,
        "quiet_s": quiet_s * quiet_runs,
        "tests": {},
    }
    for name, (make, settle) in FITTED_TESTS.items():
        out["tests"][name] = score_test(
            make, bias_runs, quiet, motion, at_s=_FIT_BIAS_AT_S, settle_s=settle
        )
        log.info("bench fusion: disagreement on the fitted noise, %s done", name)
    return out
