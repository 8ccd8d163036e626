"""The ``disagreement`` part of ``fusion-svc bench fusion``: how fast each camera-disagreement
test flags a 5 mm bias, how often it flags nothing, and what no test can beat.

Tests, on the frames of :func:`fusion_svc.bench.scenarios.simulate_frames` (the real cameras'
noise, 22.7 / 11.5 mm², 30 Hz, the trackers' filters), through the ticks central runs:

- ``cusum+cross`` — central's test (:class:`~fusion_svc.central.gate.cusum.
  CusumDisagreement` with its defaults: the difference test and the cross test, which names
  the camera);
- ``cusum`` — the difference test alone (``h_fast`` = 0: what central ran before);
- ``chi2-tracks`` — the per-tick χ² test on the two local tracks
  (:class:`~fusion_svc.bench.track_chi2.TrackChi2` with the Bar-Shalom-Campo
  cross-covariance), for comparison.

Per test: for a bias of ±5 mm in each camera from 10 s (``runs`` seeds each, alternating
sign), the delay to the first flag (median, p90, fraction within 0.5 s) and, for a test that
names a camera, how often it named the right one; false-alarm episodes per minute over
``quiet_runs`` × ``quiet_s`` of a static head (from the start: a test must not trip while
it settles either) and the fraction of that time the beam was held (the flag up, or a camera it
named still out of the fusion: central holds the beam for both); false-alarm episodes in
the motion scenarios (the 10 mm raise,
the drift, the dropout and restart, and three controlled approaches of 10 mm with time
constants of 1.5, 3 and 5 s; ``mc_runs`` seeds each). ``tradeoff`` repeats the bias and
quiet runs of ``cusum+cross`` for other ``h_fast`` and of ``cusum`` for other ``h``.

``bias_outcome`` (:func:`bias_outcome`): what central as shipped (its default fusion and
test, through the real :class:`~fusion_svc.central.core.CentralCore`) does with a bias that
lasts —
``runs`` runs per camera of their own, 30 s from the onset: how far the fused depth strays
while the beam is still on, and which cameras the fusion is left with at the end (the first
flag's naming, above, does not tell: a camera may be named after it, or never).

``oracle`` (:func:`oracle_bound`): a test that knows the true head depth and watches one
camera's depths — the information limit for that camera. Page's CUSUM for several ``h`` and a
fixed 0.5 s window mean for several thresholds, each with its median delay, fraction within
0.5 s and false alarms per minute over an hour.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from ..central.fusion import DEFAULT_METHOD
from ..central.gate.base import Disagreement, DisagreementTest
from ..central.gate.camera_gate import CameraGate
from ..central.gate.cusum import CusumDisagreement
from ..central.gate.health import SafetyMonitor
from ..config import SENSORS
from ..wire import TrackFrame
from .scenarios import NOISE_VAR, SCENARIOS, Scenario, simulate_frames, static_truth
from .scoring import WARMUP_S, arrivals, bench_core, central_ticks
from .track_chi2 import TrackChi2

__all__ = [
    "TESTS",
    "cameras_hold_beam",
    "flag_times",
    "flag_episodes",
    "score_test",
    "bias_outcome",
    "disagreement_stats",
    "oracle_bound",
    "gauss_markov",
]

BIAS_MM = 5.0
BIAS_AT_S = 10.0
#: how long the bias of ``bias_outcome``'s runs lasts, s
BIAS_LASTS_S = 30.0
#: time constants of the controlled approaches among the motion runs, s
APPROACH_TAU_S = (1.5, 3.0, 5.0)


def _approach(tau: float) -> Callable[[float], tuple[float, float]]:
    """A 10 mm raise from 10 s as the controller makes it: critically damped, time constant
    ``tau`` (peak rate 10/(e·tau) mm/s) — slow and long, unlike the bench's 2 s raise."""

    def truth(t: float) -> tuple[float, float]:
        if t < 10.0:
            return 700.0, 0.0
        u = (t - 10.0) / tau
        e = math.exp(-u)
        return 700.0 - 10.0 * (1.0 - (1.0 + u) * e), -10.0 * u * e / tau

    return truth


def cameras_hold_beam(gate: CameraGate, result: Disagreement | None) -> bool:
    """Whether the cameras hold the beam after the tick that gave ``result`` (as
    :meth:`CameraGate.update` returned it): the test's flag is up, or a camera it named is
    still out of the fusion (central's core gives the reason for both)."""
    return bool(result is not None and result.flagged) or gate.shifted.name is not None


#: test name → factory
TESTS: dict[str, Callable[[], DisagreementTest]] = {
    "cusum+cross": CusumDisagreement,
    "cusum": lambda: CusumDisagreement(h_fast=0.0),
    "chi2-tracks": TrackChi2,
}


def flag_times(sc: Scenario, frames: list[TrackFrame], test: DisagreementTest) -> np.ndarray:
    """``(t, flagged, suspect, held)`` rows of ``test`` at each tick with two healthy tracks
    (``suspect``: index in :data:`~fusion_svc.config.SENSORS`, −1 for none; ``held``: the
    beam held for the cameras, as central holds it: the flag up, or a named camera still out
    of the fusion until the cameras have agreed for 5 s). Ticks run through
    :class:`~fusion_svc.central.gate.camera_gate.CameraGate`: the test is reset whenever a
    sensor is not healthy, as central does (the test alone: no fusion is run)."""
    rows = []
    gate, safety = CameraGate(test), SafetyMonitor(timeout_s=0.5)
    for t, new in arrivals(sc, frames):
        for f in new:
            safety.add(f)
            test.add(f)
        r, _ = gate.update(t, safety.assess(t).healthy)
        if r is None:
            continue
        who = r.suspect
        rows.append(
            (t, r.flagged, SENSORS.index(who) if who in SENSORS else -1, cameras_hold_beam(gate, r))
        )
    return np.array(rows, dtype=float).reshape(-1, 4)


def flag_episodes(rows: np.ndarray, t_from: float) -> tuple[int, float]:
    """(flag episodes, minutes) of the rows from ``t_from`` on (a flag already up then, with
    ``t_from`` > 0, is the tail of the start-up hold, not an episode)."""
    up0 = 0.0
    if t_from > 0:
        before = rows[rows[:, 0] < t_from]
        up0 = float(before[-1, 1]) if len(before) else 0.0
    rows = rows[rows[:, 0] >= t_from]
    if len(rows) < 2:
        return 0, 0.0
    return int(np.sum(np.diff(np.r_[up0, rows[:, 1]]) > 0)), (rows[-1, 0] - rows[0, 0]) / 60.0


def _delays(d: list[float]) -> dict[str, Any]:
    """Median, p90 (of the runs, a missed run counting as ∞) and fraction within 0.5 s; None
    for each when no run could be scored (every one had a false alarm up at the onset)."""
    if not d:
        return {"delay_median_s": None, "delay_p90_s": None, "within_0_5_s": None}
    a = np.array(d)

    def q(p: float) -> float:  # linear interpolation; between two ∞ it is ∞, not nan
        with np.errstate(invalid="ignore"):
            v = float(np.quantile(a, p))
        return math.inf if math.isnan(v) else round(v, 3)

    return {
        "delay_median_s": q(0.5),
        "delay_p90_s": q(0.9),
        "within_0_5_s": round(float(np.mean(a <= 0.5)), 3),
    }


def score_test(
    make: Callable[[], DisagreementTest],
    bias_runs,
    quiet,
    motion_runs,
    *,
    at_s: float = BIAS_AT_S,
    settle_s: float = 0.0,
) -> dict[str, Any]:
    """Delays (bias from ``at_s``), false episodes at rest and in the motion runs (counted
    from ``settle_s``: a test that holds the beam until it has seen enough, by design)."""
    out: dict[str, Any] = {}
    for sensor in SENSORS:
        delays, named, up = [], [], 0
        for sc, fr in bias_runs[sensor]:
            rows = flag_times(sc, fr, make())
            before = rows[rows[:, 0] < at_s]
            if len(before) and before[-1, 1] > 0:  # a false alarm still up at the onset
                up += 1
                continue
            hit = rows[(rows[:, 0] >= at_s) & (rows[:, 1] > 0)]
            delays.append(float(hit[0, 0] - at_s) if len(hit) else math.inf)
            if len(hit) and hit[0, 2] >= 0:
                named.append(SENSORS[int(hit[0, 2])] == sensor)
        out[sensor] = (
            _delays(delays)
            | {"flag_up_at_onset": up}
            | (
                {"named_right": round(float(np.mean(named)), 3), "named": len(named)}
                if named
                else {}
            )
        )
    ep = minutes = held = ticks = 0.0
    for sc, fr in quiet:
        rows = flag_times(sc, fr, make())
        e, m = flag_episodes(rows, settle_s)
        ep, minutes = ep + e, minutes + m
        rows = rows[rows[:, 0] >= settle_s]
        held, ticks = held + float(np.sum(rows[:, 3])), ticks + len(rows)
    out["false_episodes"] = int(ep)
    out["false_episodes_per_min"] = round(ep / minutes, 4) if minutes else math.nan
    out["false_hold_fraction"] = round(held / ticks, 5) if ticks else math.nan
    moving = {}
    for sc, fr in motion_runs:
        e, _ = flag_episodes(flag_times(sc, fr, make()), settle_s)
        moving[sc.name] = moving.get(sc.name, 0) + e
    out["false_episodes_in_motion_runs"] = moving
    return out


def bias_outcome(
    bias_runs: dict[str, list[tuple[Scenario, list[TrackFrame]]]],
    *,
    make: Callable[[], DisagreementTest] = CusumDisagreement,
    method: str = DEFAULT_METHOD,
    at_s: float = BIAS_AT_S,
) -> dict[str, Any]:
    """Central's tick on each bias run (``bias_runs[sensor]``: that camera biased from
    ``at_s``), ticked by :class:`~fusion_svc.central.core.CentralCore` with the fusion
    ``method`` and the test ``make()``: the beam held while the test flags or a camera is
    out, the fusion on the cameras the gate trusts.

    Per camera: ``beam_on_err_mm``, the largest ``|fused − true|`` depth from the onset to the
    first held tick (median, p90, max over the runs; 0 when held at once), beside
    ``rest_err_mm``, the same over as many ticks just before the onset (what the noise alone
    gives); ``ended_with``, the cameras the fusion used at the last tick: ``other`` (the
    shifted one left out), ``shifted`` (the other one left out: the wrong camera named),
    ``both`` (none named, or the beam never held) or ``none``; ``not_held``, runs whose beam
    was never held after the onset; ``released``, runs whose beam was on again, the bias still
    there, after the first hold; ``up_at_onset``, runs left out of all of these because the
    beam was already held at the onset (a false alarm just before it). A tick without a
    fused estimate counts as held and, in the rest window, is left out.
    """
    out: dict[str, Any] = {"method": method}
    for sensor in SENSORS:
        other = SENSORS[1 - SENSORS.index(sensor)]
        on, rest, up, never, released = [], [], 0, 0, 0
        ended = {"other": 0, "shifted": 0, "both": 0, "none": 0}
        for sc, fr in bias_runs[sensor]:
            errs, held, fused = [], [], frozenset()
            for tick in central_ticks(sc, fr, bench_core(method, test=make())):
                est, t = tick.estimate, tick.t
                fused = frozenset(() if est is None else est.sensors)
                if t < WARMUP_S:
                    continue
                errs.append((t, math.nan if est is None else float(est.x[0] - sc.truth(t)[0])))
                held.append(tick.beam_hold)
            ts, e, h = (
                np.array([r[0] for r in errs]),
                np.array([r[1] for r in errs]),
                np.array(held),
            )
            pre = ts < at_s
            if h[pre][-1:].any():
                up += 1
                continue
            ended[
                "other"
                if fused == {other}
                else "shifted"
                if fused == {sensor}
                else "both"
                if len(fused) == 2
                else "none"
            ] += 1
            after = np.nonzero(~pre & h)[0]
            first = after[0] if len(after) else len(ts)
            never += int(not len(after))
            released += int(not h[first:].all())
            start = int(np.argmax(~pre))
            n = first - start
            on.append(float(np.max(np.abs(e[start:first]))) if n else 0.0)
            if n and np.isfinite(e[max(0, start - n) : start]).any():
                rest.append(float(np.nanmax(np.abs(e[max(0, start - n) : start]))))
        out[sensor] = {
            "beam_on_err_mm": _spread(on),
            "rest_err_mm": _spread(rest),
            "ended_with": ended,
            "not_held": never,
            "released": released,
            "up_at_onset": up,
        }
    return out


def _spread(v: list[float]) -> dict[str, float | None]:
    """Median, p90 and max of ``v`` (mm, rounded), None for each when empty."""
    if not v:
        return {"median": None, "p90": None, "max": None}
    a = np.array(v)
    return {
        "median": round(float(np.median(a)), 3),
        "p90": round(float(np.quantile(a, 0.9)), 3),
        "max": round(float(a.max()), 3),
    }


def _bias_runs(
    runs: int, *, duration_s: float, seed: int
) -> dict[str, list[tuple[Scenario, list[TrackFrame]]]]:
    """``runs`` runs per camera of a ±5 mm bias (sign alternating) from :data:`BIAS_AT_S`,
    each its own noise: seed ``seed + 500·i + k`` for run ``k`` of camera ``i``."""
    out: dict[str, list[tuple[Scenario, list[TrackFrame]]]] = {}
    for i, sensor in enumerate(SENSORS):
        out[sensor] = []
        for k in range(runs):
            sc = Scenario(
                "bias",
                static_truth,
                duration_s=duration_s,
                bias=(sensor, BIAS_AT_S, BIAS_MM if k % 2 == 0 else -BIAS_MM),
            )
            out[sensor].append((sc, simulate_frames(sc, seed=seed + 500 * i + k)))
    return out


def disagreement_stats(
    *,
    seed: int,
    runs: int = 10,
    quiet_s: float = 600.0,
    quiet_runs: int = 4,
    mc_runs: int = 4,
    h_fast_tradeoff: tuple[float, ...] = (6.0, 8.0, 12.0),
    h_tradeoff: tuple[float, ...] = (5.0, 7.0, 9.0),
) -> dict[str, Any]:
    """Every test of :data:`TESTS` over the same runs (module docstring), the trade-offs and
    the oracle bound. Raises ValueError for more runs than the seed layout keeps apart
    (``runs`` ≤ 500 per camera, ``quiet_runs`` ≤ 1000)."""
    if not (1 <= runs <= 500 and 1 <= quiet_runs <= 1000):
        raise ValueError(
            f"disagreement_stats: expected 1..500 bias runs and 1..1000 quiet "
            f"runs (each run its own seed), found {runs} and {quiet_runs}"
        )
    bias_runs = _bias_runs(runs, duration_s=14.0, seed=seed + 1000)
    quiet_sc = Scenario("static", static_truth, duration_s=quiet_s)
    quiet = [(quiet_sc, simulate_frames(quiet_sc, seed=seed + 2000 + k)) for k in range(quiet_runs)]
    moves = [sc for sc in SCENARIOS if sc.name in ("raise", "step", "drift", "dropout")] + [
        Scenario(f"approach{tau:g}", _approach(tau), duration_s=30.0) for tau in APPROACH_TAU_S
    ]
    # each run its own noise: with one seed per r for every scenario, a false alarm at rest
    # before the move repeated itself in every scenario
    motion_runs = [
        (sc, simulate_frames(sc, seed=seed + 3000 + 101 * k + 7919 * r))
        for k, sc in enumerate(moves)
        for r in range(mc_runs)
    ]
    doc: dict[str, Any] = {
        "bias_mm": BIAS_MM,
        "runs_per_camera": runs,
        "quiet_s": quiet_s * quiet_runs,
        "motion_runs": len(motion_runs),
        "tests": {},
    }
    for name, make in TESTS.items():
        doc["tests"][name] = score_test(make, bias_runs, quiet, motion_runs)
    trade = []
    for hf in h_fast_tradeoff:
        r = score_test(lambda hf=hf: CusumDisagreement(h_fast=hf), bias_runs, quiet, [])
        trade.append({"test": "cusum+cross", "h_fast": hf} | r)
    for h in h_tradeoff:
        r = score_test(lambda h=h: CusumDisagreement(h=h, h_fast=0.0), bias_runs, quiet, [])
        trade.append({"test": "cusum", "h": h} | r)
    for r in trade:
        r.pop("false_episodes_in_motion_runs", None)
    doc["tradeoff"] = trade
    lasting = _bias_runs(runs, duration_s=BIAS_AT_S + BIAS_LASTS_S, seed=seed + 4000)
    doc["bias_outcome"] = bias_outcome(lasting) | {"lasts_s": BIAS_LASTS_S}
    doc["oracle"] = {s: oracle_bound(NOISE_VAR[s], seed=seed) for s in SENSORS}
    return doc


def oracle_bound(
    R: float,
    *,
    seed: int,
    rate_hz: float = 30.0,
    bias_mm: float = BIAS_MM,
    hs: tuple[float, ...] = (6.0, 8.0, 10.0, 12.0),
    window_s: float | tuple[float, ...] | list[float] = 0.5,
    levels_mm: tuple[float, ...] = (4.0, 4.5, 5.0),
    runs: int = 300,
    quiet_s: float = 3600.0,
    slow: tuple[float, float] | None = None,
    after_s: float = 4.0,
) -> dict[str, Any]:
    """The best a test can do on one camera's depths (noise variance ``R`` mm², white, at
    ``rate_hz``) when it knows the true head depth: the shift ``±bias_mm`` from sample 0.

    The shift starts at the instant of the first shifted sample, and a flag on the ``k``-th
    shifted sample counts ``k / rate_hz`` s (the most favourable reading: a lower bound).
    ``cusum``: Page's two-sided CUSUM at each threshold ``h`` (restarted after an alarm in the
    quiet run). ``window``: ``|mean of the last window_s of depths − truth| ≥ level``, for
    each window length. Per setting: median delay, fraction within 0.5 s, false alarms per
    minute. A run not flagged within ``after_s`` counts as missed (∞).

    ``slow = (var mm², tau s)``: the noise is not white but white (``R − var``) plus a
    stationary Gauss–Markov part (the real cameras', :mod:`fusion_svc.sysid.camera_noise`);
    the CUSUM still takes it for white noise of variance ``R``, and only the window test's
    longer windows can average the slow part down.
    """
    if slow is not None and not (0 < slow[0] < R and slow[1] > 0):
        raise ValueError(
            f"oracle_bound: expected slow = (0 < var < R = {R!r}, tau > 0), found {slow!r}"
        )
    rng = np.random.default_rng(seed)
    sd = math.sqrt(R if slow is None else R - slow[0])
    half = 0.5 * bias_mm * bias_mm
    n_after = int(after_s * rate_hz)
    shifted = bias_mm + sd * rng.standard_normal((runs, n_after))
    quiet = sd * rng.standard_normal(int(quiet_s * rate_hz))
    windows = tuple(window_s) if isinstance(window_s, (tuple, list)) else (window_s,)
    n_max = max(int(round(w * rate_hz)) for w in windows)
    gm_pre = np.zeros((runs, n_max))
    if slow is not None:
        gm = gauss_markov(rng, slow[0], math.exp(-1.0 / (rate_hz * slow[1])))
        g = gm((runs, n_max + n_after))  # one slow path through the change
        gm_pre, shifted = g[:, :n_max], shifted + g[:, n_max:]
        quiet = quiet + gm((1, quiet.size))[0]
    out: dict[str, Any] = {"R_mm2": R, "rate_hz": rate_hz, "cusum": [], "window": []}
    if slow is not None:
        out["slow"] = {"var_mm2": slow[0], "tau_s": slow[1]}

    def cusum_first(z: np.ndarray, h: float, *, restart: bool) -> list[int]:
        gp = gn = 0.0
        hits = []
        up, dn = (bias_mm * z - half) / R, (-bias_mm * z - half) / R
        for k in range(len(z)):
            gp = max(0.0, gp + up[k])
            gn = max(0.0, gn + dn[k])
            if gp >= h or gn >= h:
                hits.append(k)
                if not restart:
                    break
                gp = gn = 0.0
        return hits

    for h in hs:
        d = [
            hit[0] / rate_hz if (hit := cusum_first(row, h, restart=False)) else math.inf
            for row in shifted
        ]
        fa = len(cusum_first(quiet, h, restart=True))
        out["cusum"].append(
            {"h": h} | _delays(d) | {"false_per_min": round(fa / (quiet_s / 60.0), 4)}
        )
    for w_s in windows:
        n = int(round(w_s * rate_hz))
        kernel = np.ones(n) / n
        for level in levels_mm:
            before = sd * rng.standard_normal((runs, n)) + gm_pre[:, n_max - n :]
            d = []
            for pre, post in zip(before, shifted, strict=True):
                m = np.convolve(np.r_[pre, post], kernel, "valid")[1:]  # windows ending after 0
                hit = np.nonzero(np.abs(m) >= level)[0]
                d.append(hit[0] / rate_hz if len(hit) else math.inf)
            over = np.abs(np.convolve(quiet, kernel, "valid")) >= level
            fa = int(np.sum(np.diff(over.astype(np.int8)) > 0))
            out["window"].append(
                {"window_s": w_s, "level_mm": level}
                | _delays(d)
                | {"false_per_min": round(fa / (quiet_s / 60.0), 4)}
            )
    return out


def gauss_markov(rng: np.random.Generator, var: float, phi: float):
    """A sampler of stationary Gauss–Markov rows ``b_{k+1} = φ b_k + w`` of variance ``var``."""
    from scipy.signal import lfilter

    def draw(shape: tuple[int, int]) -> np.ndarray:
        w = math.sqrt(var * (1.0 - phi * phi)) * rng.standard_normal(shape)
        b0 = math.sqrt(var) * rng.standard_normal((shape[0], 1))  # b before the first sample
        return lfilter([1.0], [1.0, -phi], w, axis=1, zi=phi * b0)[0]

    return draw
