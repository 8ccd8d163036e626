"""``fusion-svc bench control --json OUT``: the controllers side by side, in the closed loop.

Every case is a closed-loop run of :func:`~fusion_svc.bench.closed_loop.run_closed_loop`:
central's own core with each controller, the two simulated trackers (the real cameras' noise),
the actuator's valve mapping and a simulated plant with its own parameters
(:mod:`~fusion_svc.bench.plants`), repeated over ``--seeds`` seeds (the same camera noise for
every controller at one seed). Times are from the reference's start (central's first fused
estimate); the set-point starts at the plant's rest depth.

Cases (40 s each: 10 s at rest, then a 10 mm raise, reference script ``10:-10``):
``step10`` (nominal plant: linear valve), ``step10_deadband`` (the default valve's 60 mA
inlet dead band), ``gain_x0.3``, ``gain_x3``, ``slow_x2``, ``leak``; ``patient_shift``
(nominal plant, no set-point change: the head moves 3 mm away from the camera by itself in
0.3 s at 15 s and stays there); ``testbed_fitted`` and ``testbed_fitted_matched`` (160 s: the
plant fitted to the real runs, ``config/sim-testbed.toml``, with that file's central settings,
the start-up sign check included (32 s with the profile's step); 40 s at rest, then 5 mm
toward the camera, ``40:-5``: the fitted valve reaches only 1 mm away from the camera from
its rest point; the controller is
designed on the published model, or on the fitted one for ``_matched``); ``testbed_replay``
and ``testbed_replay_gain_x0.3`` (the
set-points of the real closed-loop runs, ``closed_loop/expt*_run*_setpoint_mm.csv`` of the
SRS2015 data, each relative to the run's first fused depth, samples 1/6 s apart, for the
run's length; skipped, saying why, when the folder is absent); ``quiet`` (the head at rest
at a fixed set-point for ``--quiet-minutes``).

Per case and controller: the metrics of :mod:`~fusion_svc.bench.control_scoring` (settling,
overshoot, steady-state error, current, beam holds, ``stable``), the median over the seeds and
the per-seed lists (``per_seed``); ``patient_shift`` also ``hold_latency_ms``, from the true
error first exceeding ``central.tolerance_mm`` to the first beam hold for ``position``;
``quiet``: ``false_holds_per_hour``, the rising edges of a ``position`` beam hold per hour of
one run at the first seed. ``testbed_replay*``: the medians over every run and seed whose
set-point the plant can hold (``unreachable``: the runs left out, e.g. a real run's 22 mm
lowering on ``gain_x0.3``, whose zero-flow depth is nearer; per run in
``settings.replay.runs``, ``reachable`` per plant), and per run (``runs``) the per-seed lists
of all. Per case in ``settings.cases``, ``reachable``: whether the
plant can hold the head where the case ends, with the valves' headroom and the earliest any
controller could settle (:func:`~fusion_svc.bench.plants.reachable`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..central.control.reference import parse_ref_script
from ..config import Config, load_config
from ..errors import ConfigError
from .closed_loop import CAMERA_LEAD_S, OutputShift, check_controller, run_closed_loop
from .control_scoring import (
    LAST_S,
    SETTLE_BAND_MM,
    SETTLE_STAY_S,
    STABLE_ERROR_MM,
    hold_latency_ms,
    position_holds,
    rising_edges,
    rounded,
    score_trace,
    summarise,
)
from .plants import LEAK_SINK_MM_S, describe_plant, make_plant, reachable, testbed_config
from .recorded_noise import SRS2015
from .results import add_page_arguments, control_markdown, page_only, positive_int, write_page
from .scenarios import NOISE_VAR

__all__ = [
    "REPLAY_DT_S",
    "DEFAULT_REPLAY",
    "DEFAULT_CONTROLLERS",
    "Case",
    "CASES",
    "case_runs",
    "replay_cases",
    "run_bench",
    "merge_cases",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

#: the real closed-loop runs: set-points 1/6 s apart
#: the ``*_next`` cases' reference: a 10 mm raise at 10 s, the return at 50 s
NEXT_SCRIPT = "10:-10,50:0"
REPLAY_DT_S = 1 / 6
DEFAULT_REPLAY = SRS2015 / "closed_loop"
DEFAULT_CONTROLLERS = ("paper-lqg", "lqi")


@dataclass(frozen=True, slots=True)
class Case:
    """One closed-loop case.

    name : the JSON key;  plant : a :data:`~fusion_svc.bench.plants.PLANTS` name
    ref_script : reference offsets ``'T:OFF,...'`` (s from the reference's start : mm)
    duration_s : s;  move_at_s : s from the reference's start, the set-point change (or shift)
    shift_mm : mm, the head's own move at ``move_at_s`` (:class:`OutputShift`), 0: none
    matched : ``testbed_fitted`` plant only: central designs on the fitted model (else on the
        published one); either way with ``config/sim-testbed.toml``'s central settings
        (:func:`~fusion_svc.bench.plants.testbed_config`: its operating point, the sign check)
    """

    name: str
    plant: str
    ref_script: str = "10:-10"
    duration_s: float = 40.0
    move_at_s: float = 10.0
    shift_mm: float = 0.0
    matched: bool = False

    def disturbance(self) -> OutputShift | None:
        """The head's own move, in the run's clock (the first tick is at ``CAMERA_LEAD_S``)."""
        if not self.shift_mm:
            return None
        return OutputShift(at_s=CAMERA_LEAD_S + self.move_at_s, amp_mm=self.shift_mm)


CASES = (
    Case("step10", "nominal"),
    Case("step10_deadband", "deadband"),
    Case("gain_x0.3", "gain_x0.3"),
    Case("gain_x3", "gain_x3"),
    Case("slow_x2", "slow_x2"),
    Case("leak", "leak"),
    Case("patient_shift", "nominal", ref_script="", move_at_s=15.0, shift_mm=3.0),
    # the move after the first, on the mismatched plants: what lqi's refit of the first
    # (its gain, its speed) makes of the next; scored on the return from 50 s
    *(
        Case(f"{p}_next", p, ref_script=NEXT_SCRIPT, duration_s=90.0, move_at_s=50.0)
        for p in ("gain_x0.3", "gain_x3", "slow_x2")
    ),
    Case("testbed_fitted", "testbed_fitted", ref_script="40:-5", duration_s=160.0, move_at_s=40.0),
    Case(
        "testbed_fitted_matched",
        "testbed_fitted",
        ref_script="40:-5",
        duration_s=160.0,
        move_at_s=40.0,
        matched=True,
    ),
)


def case_runs(cfg: Config, case: Case, controller: str, seeds: list[int]) -> list[dict[str, Any]]:
    """One case's metrics, one dict per seed."""
    plant = make_plant(case.plant)
    if case.plant == "testbed_fitted":
        cfg = testbed_config(matched=case.matched)
    runs = []
    for seed in seeds:
        tr = run_closed_loop(
            cfg,
            plant,
            controller=controller,
            ref_script=case.ref_script,
            seed=seed,
            duration_s=case.duration_s,
            disturbance=case.disturbance(),
        )
        t_move = (CAMERA_LEAD_S if tr.t_ref0 is None else tr.t_ref0) + case.move_at_s
        if case.shift_mm:
            direction = -math.copysign(1.0, case.shift_mm)
        else:  # the scored move's, from the set-point before it
            before = tr.ref_mm[max(0, int(np.searchsorted(tr.t, t_move)) - 1)]
            direction = float(np.sign(tr.ref_mm[-1] - before))
        m = score_trace(tr, t_move=t_move, direction=direction)
        if case.shift_mm:
            m["hold_latency_ms"] = hold_latency_ms(tr, t_move, cfg.central.tolerance_mm)
        if tr.model_gain is not None:
            m["model_gain"] = tr.model_gain
        if tr.model_speed is not None:
            m["model_speed"] = tr.model_speed
        if tr.shifts:
            m["shifts"] = tr.shifts
        runs.append(m)
    return runs


def _reachable(cfg: Config, case: Case) -> dict[str, Any]:
    """What ``case``'s plant allows at its end (:func:`~.plants.reachable`): the final
    set-point's offset less the head's own move, under the drivers' limits."""
    steps = parse_ref_script(case.ref_script).steps
    cfg = testbed_config(matched=case.matched) if case.plant == "testbed_fitted" else cfg
    return reachable(
        make_plant(case.plant),
        (steps[-1][1] if steps else 0.0) - case.shift_mm,
        u_limits_mA=(cfg.actuator.max_outlet_mA, cfg.actuator.max_inlet_mA),
        ts=cfg.central.ts_s,
        band_mm=SETTLE_BAND_MM,
    )


def _quiet(cfg: Config, controller: str, seed: int, minutes: float) -> dict[str, Any]:
    tr = run_closed_loop(
        cfg, make_plant("nominal"), controller=controller, seed=seed, duration_s=60.0 * minutes
    )
    held = position_holds(tr)
    edges = rising_edges(held)
    hours = float(tr.t[-1] - tr.t[0] + (tr.t[1] - tr.t[0])) / 3600.0
    return {
        "false_holds_per_hour": round(edges / hours, 4),
        "position_holds": edges,
        "position_hold_fraction": round(float(np.mean(held)), 6),
        "beam_hold_fraction": round(float(np.mean(tr.beam_hold)), 6),
        "minutes": minutes,
        "seed": seed,
    }


#: the trade-offs swept: lqi's integral weight (per (mm·s)²) on these cases, and the position
#: hold's confidence factor z (hold latency on patient_shift against false holds at rest)
TRADEOFF_Q_Z = (0.03, 0.1, 0.3, 1.0)
TRADEOFF_Q_Z_CASES = ("step10", "gain_x0.3", "gain_x3", "patient_shift")
TRADEOFF_Z = (0.5, 1.0, 2.0, 3.0)
#: and lqi's refit: (``lqi_refit_band``, ``lqi_refit_window_s``, ``lqi_shift_mm``,
#: ``lqi_refit_speed``; band 0: off, shift 0: off) on these cases, with all of the bench's
#: seeds (a wrong adoption or shift is a seed's event)
TRADEOFF_REFIT = (
    (0.0, 10.0, 0.0, True),
    (1.5, 5.0, 0.0, True),
    (1.5, 7.0, 0.0, True),
    (1.5, 10.0, 0.0, True),
    (1.5, 10.0, 0.0, False),
    (1.25, 10.0, 0.0, True),
    (2.0, 10.0, 0.0, True),
    (1.5, 10.0, 1.5, True),
    (1.5, 10.0, 2.0, True),
)
TRADEOFF_REFIT_CASES = (
    "step10",
    "step10_deadband",
    "gain_x0.3",
    "gain_x3",
    "slow_x2",
    "leak",
    "patient_shift",
    "gain_x0.3_next",
    "gain_x3_next",
    "slow_x2_next",
)


def tradeoff(
    cfg: Config, seeds: list[int], quiet_minutes: float, *, refit_seeds: list[int] | None = None
) -> dict[str, Any]:
    """``lqi`` under other settings than the configuration's: its integral weight
    (``q_z``: :data:`TRADEOFF_Q_Z` on :data:`TRADEOFF_Q_Z_CASES`), the position hold's ``z``
    (:data:`TRADEOFF_Z`: ``patient_shift``'s hold latency, p90 over the seeds, and the false
    holds per hour at rest over ``quiet_minutes``) and the refit of the gain
    (:data:`TRADEOFF_REFIT` on :data:`TRADEOFF_REFIT_CASES`, over ``refit_seeds``, default
    ``seeds``: per case the median offset, the largest |offset|, the runs that adopted a gain
    and the unstable ones)."""

    def with_central(**kw: Any) -> Config:
        return dataclasses.replace(cfg, central=dataclasses.replace(cfg.central, **kw))

    cases = {c.name: c for c in CASES}
    q_z = []
    for q in TRADEOFF_Q_Z:
        c = with_central(lqi_q_z_mm2s2=q)
        row: dict[str, Any] = {"q_z_mm2s2": q}
        runs = {
            name: summarise(case_runs(c, cases[name], "lqi", seeds)) for name in TRADEOFF_Q_Z_CASES
        }
        for name, r in runs.items():
            row |= {f"{name}.{k}": r[k] for k in ("settling_s", "overshoot_mm", "ss_offset_mm")}
        row["step10.ss_rms_true_mm"] = runs["step10"]["ss_rms_true_mm"]  # the same runs
        q_z.append(row)
        log.info("bench control: trade-off q_z %g done", q)
    z = []
    for zz in TRADEOFF_Z:
        c = with_central(position_z=zz)
        lat = [r["hold_latency_ms"] for r in case_runs(c, cases["patient_shift"], "lqi", seeds)]
        finite = [math.inf if v is None else v for v in lat]
        q = _quiet(c, "lqi", seeds[0], quiet_minutes)
        z.append(
            {
                "position_z": zz,
                "hold_latency_ms_p90": rounded(float(np.percentile(finite, 90))),
                "hold_latency_ms": [rounded(v) for v in lat],
                "false_holds_per_hour": q["false_holds_per_hour"],
                "quiet_minutes": quiet_minutes,
            }
        )
        log.info("bench control: trade-off z %g done", zz)
    refit = []
    for band, window, shift, speed in TRADEOFF_REFIT:
        c = with_central(
            lqi_refit_band=band,
            lqi_refit_window_s=window,
            lqi_shift_mm=shift,
            lqi_refit_speed=speed,
        )
        for name in TRADEOFF_REFIT_CASES:
            runs_ = case_runs(c, cases[name], "lqi", refit_seeds or seeds)
            off = [r["ss_offset_mm"] for r in runs_]
            settle = [math.inf if r["settling_s"] is None else r["settling_s"] for r in runs_]
            refit.append(
                {
                    "lqi_refit_band": band,
                    "lqi_refit_window_s": window,
                    "lqi_shift_mm": shift,
                    "lqi_refit_speed": speed,
                    "case": name,
                    "settling_s": rounded(float(np.median(settle))),
                    "max_overshoot_mm": rounded(max(r["overshoot_mm"] or 0.0 for r in runs_)),
                    "ss_offset_mm": rounded(float(np.median(off))),
                    "max_abs_offset_mm": rounded(float(np.max(np.abs(off)))),
                    "adopted": sum(
                        r.get("model_gain", 1.0) != 1.0 or r.get("model_speed", 1.0) != 1.0
                        for r in runs_
                    ),
                    "shifts": sum(r.get("shifts", 0) for r in runs_),
                    "unstable": sum(not r["stable"] for r in runs_),
                    "runs": len(runs_),
                }
            )
        log.info(
            "bench control: trade-off refit band %g window %g s shift %g mm speed %s done",
            band,
            window,
            shift,
            speed,
        )
    return {"q_z": q_z, "position_z": z, "refit": refit}


def replay_cases(folder: Path) -> dict[str, tuple[str, float, float]] | None:
    """The real closed-loop runs as reference scripts: run → (script, duration s, first
    offset mm). Each set-point sample ``i`` (at ``i/6`` s) minus the run's first fused depth
    is an offset; consecutive equal offsets are one script item. None when ``folder`` is
    absent; a run without both files is left out."""
    if not folder.is_dir():
        return None
    out = {}
    for sp in sorted(folder.glob("expt*_run*_setpoint_mm.csv")):
        run_name = sp.name.removesuffix("_setpoint_mm.csv")
        fused = folder / f"{run_name}_fused_mm.csv"
        if not fused.is_file():
            continue
        setpoint = np.atleast_1d(np.loadtxt(sp))
        first = float(np.atleast_1d(np.loadtxt(fused))[0])
        items, prev = [], None
        for i, s in enumerate(setpoint):
            off = round(float(s) - first, 4)
            if off != prev:
                items.append(f"{i * REPLAY_DT_S:.4f}:{off:g}")
                prev = off
        out[run_name] = (",".join(items), setpoint.size * REPLAY_DT_S, float(setpoint[0]) - first)
    return out


def _run_replay(
    cfg: Config,
    runs: dict[str, tuple[str, float, float]],
    plant: str,
    controller: str,
    seeds: list[int],
    holdable: dict[str, bool],
) -> dict[str, Any]:
    """Every real run's set-points on ``plant``: medians over the runs and seeds whose final
    set-point the plant can hold (``holdable``: run → bool; ``unreachable``: those left out),
    and per run the per-seed lists."""
    every, per_run = [], {}
    for name, (script, duration, _) in runs.items():
        case = Case(name, plant, ref_script=script, duration_s=duration, move_at_s=0.0)
        res = case_runs(cfg, case, controller, seeds)
        if holdable[name]:
            every += res
        per_run[name] = summarise(res)["per_seed"]
    out = summarise(every) if every else {}
    out.pop("per_seed", None)
    out["unreachable"] = [n for n in runs if not holdable[n]]
    out["runs"] = per_run
    return out


def run_bench(
    cfg: Config,
    *,
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS,
    seeds: int = 4,
    seed: int = 2015,
    quiet_minutes: float = 30.0,
    cases: tuple[Case, ...] = CASES,
    replay: Path | None = DEFAULT_REPLAY,
    tradeoff_minutes: float = 0.0,
) -> dict[str, Any]:
    """Every case × controller over ``seeds`` seeds (``seed``, ``seed + 1``, ...); the JSON
    document (``replay`` None: no ``testbed_replay`` cases; ``tradeoff_minutes`` > 0: also
    :func:`tradeoff`, its quiet runs that long)."""
    for c in controllers:
        check_controller(cfg, c)
    seed_list = [seed + i for i in range(seeds)]
    doc: dict[str, Any] = {
        "cases": {},
        "default": cfg.central.controller,
        "settings": {
            "controllers": list(controllers),
            "seeds": seed_list,
            "ts_s": cfg.central.ts_s,
            "fusion": cfg.central.fusion,
            "noise_var_mm2": NOISE_VAR,
            "camera_lead_s": CAMERA_LEAD_S,
            "settle_band_mm": SETTLE_BAND_MM,
            "settle_stay_s": SETTLE_STAY_S,
            "last_s": LAST_S,
            "stable_error_mm": STABLE_ERROR_MM,
            "tolerance_mm": cfg.central.tolerance_mm,
            "leak_peak_sink_mm_s": LEAK_SINK_MM_S,
            "quiet_minutes": quiet_minutes,
            "cases": {
                c.name: {
                    "plant": c.plant,
                    "ref_script": c.ref_script,
                    "duration_s": c.duration_s,
                    "move_at_s": c.move_at_s,
                    "shift_mm": c.shift_mm,
                    "reachable": _reachable(cfg, c),
                }
                for c in cases
            },
            "plants": {},
        },
    }
    for case in cases:
        t0 = time.monotonic()
        doc["settings"]["plants"].setdefault(case.plant, describe_plant(make_plant(case.plant)))
        doc["cases"][case.name] = {
            c: summarise(case_runs(cfg, case, c, seed_list)) for c in controllers
        }
        _log_case(case.name, doc["cases"][case.name], time.monotonic() - t0)
    if replay is not None:
        _replay_into(doc, cfg, replay, controllers, seed_list)
    if tradeoff_minutes > 0 and "lqi" in controllers:
        doc["tradeoff"] = tradeoff(cfg, seed_list[:2], tradeoff_minutes, refit_seeds=seed_list)
    if quiet_minutes > 0:
        t0 = time.monotonic()
        doc["cases"]["quiet"] = {
            c: _quiet(cfg, c, seed_list[0], quiet_minutes) for c in controllers
        }
        log.info(
            "bench control: quiet (%g min) %s (%.0f s)",
            quiet_minutes,
            "  ".join(
                f"{c} {r['false_holds_per_hour']:g} false holds/h"
                for c, r in doc["cases"]["quiet"].items()
            ),
            time.monotonic() - t0,
        )
    return doc


def merge_cases(base: dict[str, Any], part: dict[str, Any]) -> dict[str, Any]:
    """``base`` (an earlier document) with ``part``'s cases put in (added or replaced), their
    settings and plants too; ``settings.partial_runs`` gains ``part``'s cases, seeds,
    controllers and wall time, so the page says which figures come from which run."""
    out = json.loads(json.dumps(base))
    st, pst = out.setdefault("settings", {}), part["settings"]
    for name, row in part["cases"].items():
        out.setdefault("cases", {})[name] = row
        st.setdefault("cases", {})[name] = pst["cases"][name]
    for plant, d in pst.get("plants", {}).items():
        st.setdefault("plants", {})[plant] = d
    st.setdefault("partial_runs", []).append(
        {
            "cases": list(part["cases"]),
            "seeds": pst["seeds"],
            "controllers": pst["controllers"],
            "wall_s": pst.get("wall_s"),
        }
    )
    return out


def _replay_into(
    doc: dict[str, Any], cfg: Config, folder: Path, controllers: tuple[str, ...], seeds: list[int]
) -> None:
    """The ``testbed_replay`` cases (nominal plant, ``gain_x0.3``) into ``doc``, or why not."""
    runs = replay_cases(folder)
    names = (("testbed_replay", "nominal"), ("testbed_replay_gain_x0.3", "gain_x0.3"))
    if runs is None:
        why = f"{folder} not found"
    elif not runs:
        why = f"no run in {folder} with both *_setpoint_mm.csv and *_fused_mm.csv"
    if not runs:
        for name, _ in names:
            doc["cases"][name] = f"skipped: {why}"
        log.info("bench control: testbed_replay skipped: %s", why)
        return
    reach = {
        n: {plant: _reachable(cfg, Case(n, plant, ref_script=s)) for _, plant in names}
        for n, (s, _, _) in runs.items()
    }
    doc["settings"]["replay"] = {
        "folder": str(folder),
        "runs": {
            n: {
                "ref_script": s,
                "duration_s": round(d, 4),
                "offset_mm": round(o, 4),
                "reachable": reach[n],
            }
            for n, (s, d, o) in runs.items()
        },
    }
    for name, plant in names:
        t0 = time.monotonic()
        doc["settings"]["plants"].setdefault(plant, describe_plant(make_plant(plant)))
        holdable = {n: bool(reach[n][plant]["reachable"]) for n in runs}
        doc["cases"][name] = {
            c: _run_replay(cfg, runs, plant, c, seeds, holdable) for c in controllers
        }
        _log_case(name, doc["cases"][name], time.monotonic() - t0)


def _log_case(name: str, row: dict[str, Any], wall_s: float) -> None:
    def fmt(v: Any) -> str:
        return "—" if v is None else f"{v:.2f}"

    log.info(
        "bench control: %s %s (%.0f s)",
        name,
        "  ".join(
            f"{c}: settle {fmt(r['settling_s'])} s, offset {fmt(r['ss_offset_mm'])} mm, "
            f"{'stable' if r['stable'] else 'UNSTABLE'}"
            for c, r in row.items()
        ),
        wall_s,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_page_arguments(p, "docs/results/control.md")
    p.add_argument(
        "--controllers",
        default=",".join(DEFAULT_CONTROLLERS),
        metavar="A,B",
        help=f"comma-separated controllers (default {','.join(DEFAULT_CONTROLLERS)})",
    )
    p.add_argument(
        "--seeds",
        type=positive_int,
        default=4,
        metavar="N",
        help="runs per case and controller, each with its own camera noise (default 4: the "
        "whole bench takes a few minutes)",
    )
    p.add_argument("--seed", type=int, default=2015, help="the first seed (default 2015)")
    p.add_argument(
        "--quiet-minutes",
        type=float,
        default=30.0,
        metavar="M",
        help="simulated minutes at rest for false_holds_per_hour (default 30; 0: skip)",
    )
    p.add_argument(
        "--tradeoff-minutes",
        type=float,
        default=10.0,
        metavar="M",
        help="also sweep lqi's integral weight and the position hold's z (two seeds, quiet "
        "runs of M simulated minutes; default 10; 0: skip)",
    )
    p.add_argument(
        "--replay",
        type=Path,
        default=DEFAULT_REPLAY,
        help="folder of the real closed-loop runs (default: ../shared/data/srs2015/"
        "closed_loop; testbed_replay is skipped when absent)",
    )
    p.add_argument(
        "--cases",
        default="",
        metavar="A,B",
        help="run only these cases (default: all); testbed_replay, the trade-off and quiet "
        "are then skipped",
    )
    p.add_argument(
        "--update",
        type=Path,
        metavar="IN",
        help="with --cases: merge the cases run into this earlier --json document (the other "
        "cases keep their figures; settings.partial_runs records what was rerun, with which "
        "seeds) and write the result to --json",
    )
    p.add_argument(
        "--config", default=None, help="TOML configuration file (default: built-in defaults)"
    )


def run(args: argparse.Namespace) -> int:

    if page_only(args, control_markdown, bench="control"):
        log.info("wrote %s", args.markdown)
        return 0
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if not controllers:
        raise ConfigError(f"--controllers: expected one name or more, found {args.controllers!r}")
    for name in ("quiet_minutes", "tradeoff_minutes"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"--{name.replace('_', '-')}: expected >= 0, found {v!r}")
    names = [c.strip() for c in args.cases.split(",") if c.strip()]
    known = {c.name: c for c in CASES}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"--cases: expected some of {', '.join(known)}, found {unknown}")
    if args.update is not None and not names:
        raise ConfigError("--update: expected --cases NAME,... to rerun, found none")
    t0 = time.monotonic()
    doc = run_bench(
        load_config(args.config),
        controllers=controllers,
        seeds=args.seeds,
        seed=args.seed,
        quiet_minutes=0.0 if names else args.quiet_minutes,
        cases=tuple(known[n] for n in names) if names else CASES,
        replay=None if names else args.replay,
        tradeoff_minutes=0.0 if names else args.tradeoff_minutes,
    )
    doc["settings"]["wall_s"] = round(time.monotonic() - t0, 1)
    if args.update is not None:
        doc = merge_cases(json.loads(args.update.read_text()), doc)
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    log.info("wrote %s (%.0f s)", args.json, time.monotonic() - t0)
    if args.markdown is not None:
        write_page(control_markdown(doc, source=str(args.json)), args.markdown)
        log.info("wrote %s", args.markdown)
    return 0
