"""Central's tick on simulated runs, and the fusion metrics the bench scores it by.

:func:`bench_core` builds central's own core (:class:`~fusion_svc.central.core.CentralCore`)
as the bench runs it; :func:`central_ticks` drives it on a simulated clock every 0.048 s
(:func:`arrivals`: the frames sent by each tick). :func:`score_runs` runs a fusion method
through it over several runs of a scenario and gives the metrics of
:mod:`fusion_svc.bench.fusion`: ``rmse_mm`` of the fused depth against truth, ``nees_mean``,
``nees_in_bounds`` (fraction of ticks with the 2-dof NEES inside the two-sided 95 % χ² bounds;
``nees_below`` / ``nees_above``: the fractions outside, too cautious / too sure),
``fused_std_mm`` (std of the fused-depth error, per run, rms over runs) and ``max_step_mm``
(largest tick-to-tick jump of the fused-depth error). The first ``WARMUP_S`` (filter
start-up) are not scored.
"""

from __future__ import annotations

import functools
from typing import Any, Iterator

import numpy as np

from ..central.control.lqg import LQGController
from ..central.control.reference import Reference
from ..central.core import CentralCore, Tick
from ..central.fusion import ImmParams, make_fuser
from ..central.gate.base import DisagreementTest
from ..central.gate.cusum import CusumDisagreement
from ..central.gate.health import SafetyMonitor
from ..wire import TrackFrame
from .scenarios import TS, Q, Scenario

__all__ = [
    "WARMUP_S",
    "NEES_BOUNDS",
    "arrivals",
    "bench_core",
    "central_ticks",
    "score_method",
    "score_runs",
]

WARMUP_S = 3.0
NEES_BOUNDS = (0.05063561596857975, 7.377758908227871)  # chi2.ppf([0.025, 0.975], 2)


def arrivals(sc: Scenario, frames: list[TrackFrame]) -> Iterator[tuple[float, list[TrackFrame]]]:
    """Yield ``(t, new)`` at each central tick of ``sc`` (every ``TS`` s): the frames
    (in arrival order) whose ``t_send`` is past by then and were not yielded before."""
    i, t = 0, 0.0
    while t < sc.duration_s:
        t += TS
        j = i
        while j < len(frames) and frames[j].t_send <= t:
            j += 1
        yield t, frames[i:j]
        i = j


@functools.cache
def _controller() -> LQGController:
    """The published LQG (immutable; each core carries its own state)."""
    return LQGController()


def bench_core(
    method: str, *, params: ImmParams | None = None, test: DisagreementTest | None = None
) -> CentralCore:
    """Central's core as the bench runs it: fusion ``method`` (with ``params``) at the
    trackers' σ_a², sensor health with a 0.5 s timeout, the disagreement test ``test``
    (central's default CUSUM when None), the published LQG steering to the first fused depth."""
    return CentralCore(
        fuser=make_fuser(method, sigma_a2=Q, params=params),
        safety=SafetyMonitor(timeout_s=0.5),
        controller=_controller(),
        reference=Reference(),
        disagreement=CusumDisagreement() if test is None else test,
    )


def central_ticks(sc: Scenario, frames: list[TrackFrame], core: CentralCore) -> Iterator[Tick]:
    """Run ``core`` over the run: at each tick, the frames arrived by then, then one tick."""
    for t, new in arrivals(sc, frames):
        for f in new:
            core.add(f)
        yield core.tick(t)


def score_method(
    method: str, sc: Scenario, frames: list[TrackFrame], *, params: Any = None
) -> dict[str, float]:
    """Run one method over one scenario's frames; the metrics of the module docstring."""
    err, nees = _errors(method, sc, frames, params)
    return _metrics(err, nees)


def _errors(
    method: str,
    sc: Scenario,
    frames: list[TrackFrame],
    params: Any,
    *,
    score_from: float = WARMUP_S,
    test: Any = CusumDisagreement,
) -> tuple[np.ndarray, np.ndarray]:
    """Fused-state errors and NEES at the ticks from ``score_from`` (s) on; every frame is
    fed from the start. ``test``: the disagreement test's factory (central's default)."""
    err, nees = [], []
    for tick in central_ticks(sc, frames, bench_core(method, params=params, test=test())):
        est, t = tick.estimate, tick.t
        if est is None or t < score_from:
            continue
        e = est.x - np.array(sc.truth(t))
        err.append(e)
        nees.append(float(e @ np.linalg.solve(est.P, e)))
    return np.array(err).reshape(-1, 2), np.array(nees)


def _metrics(err_a: np.ndarray, nees_a: np.ndarray, *, runs: int = 1) -> dict[str, float]:
    """Metrics of the pooled ticks of ``runs`` runs (each run's rows in order)."""
    per_run = np.array_split(err_a[:, 0], runs)
    return {
        "rmse_mm": float(np.sqrt(np.mean(err_a[:, 0] ** 2))),
        "nees_mean": float(np.mean(nees_a)),
        "nees_in_bounds": float(np.mean((nees_a >= NEES_BOUNDS[0]) & (nees_a <= NEES_BOUNDS[1]))),
        "nees_below": float(np.mean(nees_a < NEES_BOUNDS[0])),
        "nees_above": float(np.mean(nees_a > NEES_BOUNDS[1])),
        "fused_std_mm": float(np.sqrt(np.mean([np.var(e) for e in per_run]))),
        "max_step_mm": float(max(np.max(np.abs(np.diff(e))) for e in per_run)),
    }


def score_runs(
    method: str,
    runs: list[tuple[Scenario, list[TrackFrame]]],
    *,
    params: Any = None,
    score_from: float = WARMUP_S,
    test: Any = CusumDisagreement,
) -> dict[str, float]:
    """One method over several runs (Monte Carlo) of a scenario, ticks pooled: a single
    30 s run holds only ~15 independent NEES values of the slow ``adaptive`` filter, too few
    to tell a 90 % from a 95 % in-bounds fraction. Ticks before ``score_from`` (s) are not
    scored; ``test`` makes the disagreement test the ticks run through (central's default).
    Raises ValueError when a run has fewer than two ticks with a fused estimate."""
    parts = [_errors(method, sc, fr, params, score_from=score_from, test=test) for sc, fr in runs]
    n = min(len(e) for e, _ in parts)
    if n < 2:
        raise ValueError(
            f"{method}: a run has {n} tick(s) with a fused estimate from "
            f"{score_from:g} s on, too few to score"
        )
    err = np.concatenate([e[:n] for e, _ in parts])
    nees = np.concatenate([v[:n] for _, v in parts])
    return _metrics(err, nees, runs=len(parts))
