"""``fusion-svc bench control-design --json OUT``: ``lqi``'s weights on the linear closed loop.

Each setting of ``lqi`` (every combination of ``--r-u``, ``--q-z``, ``--kf-q``, ``--ff-weight``,
``--integrate``, after the configured one) is judged without noise (:mod:`.control_linear`):
on the linear closed loop of the plants ``nominal``, ``gain_x0.3``, ``gain_x3``, ``slow_x2`` ×
the fused depth at rest and moving (stable, slowest time constant, the noise-only rms of the
head and the command), and on one noise-free run of each of the bench's cases (``--cases``:
settling, overshoot, offset, …). Beside them, per case, what the plant allows
(:func:`~.plants.reachable`). ``bench control`` confirms a choice with the cameras'
noise and the real fusion (``--confirm``); ``--limit`` adds how fast the feedback of two
controller families gets at the cameras' noise at best (:mod:`.control_limit`, key
``limit``). JSON: ``{"bench": "control-design", "settings": {...},
"reachable": {CASE: {...}}, "rows": [{"weights": {...}, "linear": {PLANT/FUSED: {...}},
"cases": {CASE/FUSED: {...}}, ...}]}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config, load_config
from ..errors import ConfigError
from .control import CASES, case_runs
from .control_design_page import design_markdown
from .control_limit import limit
from .control_linear import (
    ROBUST_PLANTS,
    deterministic_case,
    final_offset_mm,
    fused_depth_filter,
    loop_matrices,
    loop_summary,
    lqi_from_config,
    r_eff_mm2,
    slowest_mode,
)
from .control_scoring import SETTLE_BAND_MM, summarise
from .plants import make_plant, reachable
from .results import add_page_arguments, page_only, positive_int, write_page

__all__ = [
    "DESIGN_CASES",
    "GRID",
    "evaluate",
    "sweep",
    "confirm",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

#: the bench's cases run noise-free
DESIGN_CASES = ("step10", "gain_x0.3", "gain_x3", "slow_x2", "leak", "patient_shift")


def evaluate(cfg: Config, weights: dict[str, Any], cases: tuple[str, ...] = DESIGN_CASES) -> dict:
    """One setting of ``lqi`` (``weights`` override ``cfg``): the linear loop per plant ×
    fused-depth model and the noise-free cases under each fused-depth model."""
    ts = cfg.central.ts_s
    ctl = lqi_from_config(cfg, **weights)
    r = r_eff_mm2(ts)
    fusers = {"quiet": cfg.central.fusion_q_quiet, "move": cfg.central.fusion_q_move}
    linear = {}
    for p in ROBUST_PLANTS:
        model = make_plant(p).model
        for name, q in fusers.items():
            loop = loop_matrices(ctl, model, fused_depth_filter(q, ts, r))
            linear[f"{p}/{name}"] = loop_summary(loop, ts, r)
    known = {c.name: c for c in CASES}
    runs = {
        f"{c}/{name}": deterministic_case(cfg, known[c], lqi_from_config(cfg, **weights), q)
        for c in cases
        for name, q in fusers.items()
    }
    worst = [v["slowest_s"] for v in linear.values()]
    return {
        "weights": weights,
        "K_x_mA_per_mm": [round(v / 1000.0, 4) for v in ctl.K_x],
        "K_z_mA_per_mm_s": round(ctl.K_z / 1000.0, 5),
        "stable_all": all(v["stable"] for v in linear.values()),
        "slowest_s_worst": None if None in worst else max(worst),
        "linear": linear,
        "cases": runs,
    }


#: the weights :func:`sweep` tries by default (every combination)
GRID: dict[str, tuple[Any, ...]] = {
    "r_u_mA2": (1.0, 0.3, 0.1, 0.03, 0.01),
    "q_z_mm2s2": (0.03, 0.1, 0.3, 1.0),
    "kf_q_mm2": (1e-4, 1e-3, 1e-2),
    "ff_weight": (1.0,),
    "integrate": ("measured",),
}
_KW = {
    "r_u_mA2": "r_u_mA2",
    "q_z_mm2s2": "q_z_mm2s2",
    "integrate": "integrate",
    "ff_weight": "ff_weight",
}


def _weights(row: dict[str, Any]) -> dict[str, Any]:
    """A grid row (config units) as :class:`LQIController` keywords."""
    out = {k: v for k, v in row.items() if k in _KW}
    if "kf_q_mm2" in row:
        out["kf_q"] = row["kf_q_mm2"] * 1e-6
    return out


def _filter_mode(q: float, ts: float) -> dict[str, Any]:
    F, L = fused_depth_filter(q, ts, r_eff_mm2(ts))
    return slowest_mode((np.eye(2) - np.outer(L, [1.0, 0.0])) @ F, ts)


def sweep(
    cfg: Config, grid: dict[str, tuple[Any, ...]] = GRID, cases: tuple[str, ...] = DESIGN_CASES
) -> dict[str, Any]:
    """:func:`evaluate` over every combination of ``grid`` (config units), after the
    configuration's own setting (as configured; integrating the estimate; with a feed-forward
    weight of 0.5 and 0); with each case's :func:`reachable`."""
    known = {c.name: c for c in CASES}
    ts = cfg.central.ts_s
    u_lim = (cfg.actuator.max_outlet_mA, cfg.actuator.max_inlet_mA)
    fusers = {"at rest": cfg.central.fusion_q_quiet, "moving": cfg.central.fusion_q_move}
    c = cfg.central
    here = {"r_u_mA2": c.lqi_r_u_mA2, "q_z_mm2s2": c.lqi_q_z_mm2s2, "kf_q_mm2": c.lqi_kf_q_mm2}
    # the configured weights first: as they are, with the former integrator (of the estimate)
    # and with a partial feed-forward
    rows = [dict(here, integrate="measured", configured=True), dict(here, integrate="estimate")]
    rows += [dict(here, integrate="measured", ff_weight=a) for a in (0.5, 0.0)]
    keys = list(grid)
    rows += [
        dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))
    ]
    out = []
    for row in rows:
        w = {k: v for k, v in row.items() if k != "configured"}
        ev = evaluate(cfg, _weights(w), cases)
        ev["weights"] = row
        out.append(ev)
        log.info(
            "control-design: %s: stable %s, slowest %s s",
            w,
            ev["stable_all"],
            ev["slowest_s_worst"],
        )
    return {
        "bench": "control-design",
        "settings": {
            "ts_s": ts,
            "r_eff_mm2": round(r_eff_mm2(ts), 4),
            "fusion_q_mm2_s3": {"quiet": c.fusion_q_quiet, "move": c.fusion_q_move},
            "plants": list(ROBUST_PLANTS),
            "cases": list(cases),
            "grid": {k: list(v) for k, v in grid.items()},
            "q_y_mm2": c.lqi_q_y_mm2,
            "kf_r_mm2": c.lqi_kf_r_mm2,
        },
        # the loop's parts: each plant's own slowest mode, the fused depth's filter at rest
        # and moving (its error dynamics (I − L H) F: how fast it follows the head)
        "parts": {
            **{f"plant {p}": slowest_mode(make_plant(p).model.A, ts) for p in ROBUST_PLANTS},
            **{f"fused depth, {name}": _filter_mode(q, ts) for name, q in fusers.items()},
        },
        "reachable": {
            n: reachable(
                make_plant(known[n].plant),
                final_offset_mm(known[n]) - known[n].shift_mm,
                u_limits_mA=u_lim,
                ts=ts,
                band_mm=SETTLE_BAND_MM,
            )
            for n in cases
        },
        "rows": out,
    }


def _central(cfg: Config, weights: dict[str, Any]) -> Config:
    """``cfg`` with a grid row's weights (config units) as central's ``lqi_*`` keys."""
    keys = {"r_u_mA2": "lqi_r_u_mA2", "q_z_mm2s2": "lqi_q_z_mm2s2", "kf_q_mm2": "lqi_kf_q_mm2"}
    kw = {keys[k]: v for k, v in weights.items() if k in keys}
    return dataclasses.replace(cfg, central=dataclasses.replace(cfg.central, **kw))


def confirm(
    cfg: Config, rows: list[dict[str, Any]], seeds: list[int], cases: tuple[str, ...]
) -> list[dict[str, Any]]:
    """Each of ``rows`` (config units: ``r_u_mA2``, ``q_z_mm2s2``, ``kf_q_mm2``) run as ``bench
    control`` runs it (:func:`~.control.case_runs`: the cameras' noise, the real fusion and
    core) on ``cases`` over ``seeds``: per case the medians and per-seed lists."""
    known = {c.name: c for c in CASES}
    out = []
    for w in rows:
        c = _central(cfg, w)
        res = {n: summarise(case_runs(c, known[n], "lqi", seeds)) for n in cases}
        out.append({"weights": w, "seeds": seeds, "cases": res})
        log.info("control-design: confirmed %s", w)
    return out


def _floats(flag: str, text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"{flag}: expected comma-separated numbers, found {text!r}") from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise ConfigError(f"{flag}: expected comma-separated numbers > 0, found {text!r}")
    return vals


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_page_arguments(p, "docs/results/control-design.md")
    for flag, key in (("--r-u", "r_u_mA2"), ("--q-z", "q_z_mm2s2"), ("--kf-q", "kf_q_mm2")):
        p.add_argument(
            flag,
            default=",".join(f"{v:g}" for v in GRID[key]),
            metavar="A,B",
            help=f"central.lqi_{key} values to try (default %(default)s)",
        )
    p.add_argument(
        "--ff-weight",
        default="1",
        metavar="A,B",
        help="shares (0..1] of the reference model's feed-forward to try (default 1)",
    )
    p.add_argument(
        "--integrate",
        default="measured",
        metavar="A,B",
        help="what the integrator integrates: measured, estimate (default measured)",
    )
    p.add_argument(
        "--confirm",
        default="",
        metavar="R:Q:K,...",
        help="also run these settings (r_u:q_z:kf_q) and the configured one as bench control "
        "does, with the cameras' noise (default: none)",
    )
    p.add_argument(
        "--confirm-seeds",
        type=positive_int,
        default=2,
        metavar="N",
        help="seeds of each --confirm run, from 2015 (default 2)",
    )
    p.add_argument(
        "--cases",
        default=",".join(DESIGN_CASES),
        metavar="A,B",
        help="the bench's cases to run noise-free (default %(default)s)",
    )
    p.add_argument(
        "--limit",
        action="store_true",
        help="also search the fastest feedback two controller families (lqi on a wider grid, "
        "an optimised PID) reach at the cameras' noise (fusion_svc/bench/control_limit.py; "
        "a few minutes)",
    )
    p.add_argument(
        "--limit-noise",
        default="0.3:20,0.3:80,0.5:80",
        metavar="MM:MA,...",
        help="--limit's bounds on the nominal loop's noise-only rms, head mm : command mA, "
        "one search per pair (default %(default)s: the target's 0.3 mm, then looser)",
    )
    p.add_argument(
        "--config", default=None, help="TOML configuration file (default: built-in defaults)"
    )


def run(args: argparse.Namespace) -> int:
    if page_only(args, design_markdown, bench="control-design"):
        return 0
    integ = tuple(x.strip() for x in args.integrate.split(",") if x.strip())
    bad = [x for x in integ if x not in ("measured", "estimate")]
    if bad or not integ:
        raise ConfigError(
            f"--integrate: expected measured and/or estimate, found {args.integrate!r}"
        )
    ff = _floats("--ff-weight", args.ff_weight)
    if any(v > 1.0 for v in ff):
        raise ConfigError(f"--ff-weight: expected values in (0, 1], found {args.ff_weight!r}")
    grid = {
        "r_u_mA2": _floats("--r-u", args.r_u),
        "q_z_mm2s2": _floats("--q-z", args.q_z),
        "kf_q_mm2": _floats("--kf-q", args.kf_q),
        "ff_weight": ff,
        "integrate": integ,
    }
    cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
    known = [c.name for c in CASES]
    if not cases or any(c not in known for c in cases):
        raise ConfigError(f"--cases: expected some of {', '.join(known)}, found {args.cases!r}")
    extra = []
    for item in (x.strip() for x in args.confirm.split(",") if x.strip()):
        parts = item.split(":")
        if len(parts) != 3:
            raise ConfigError(f"--confirm: item {item!r} expected R_U:Q_Z:KF_Q")
        vals = _floats("--confirm", ",".join(parts))
        extra.append(dict(zip(("r_u_mA2", "q_z_mm2s2", "kf_q_mm2"), vals, strict=True)))
    bounds = []
    for item in (x.strip() for x in args.limit_noise.split(",") if x.strip()):
        pair = _floats("--limit-noise", item.replace(":", ","))
        if len(pair) != 2:
            raise ConfigError(f"--limit-noise: item {item!r} expected MM:MA")
        bounds.append((pair[0], pair[1]))
    if not bounds:
        raise ConfigError(f"--limit-noise: expected MM:MA[,MM:MA...], found {args.limit_noise!r}")
    cfg = load_config(args.config)
    t0 = time.monotonic()
    doc = sweep(cfg, grid, cases)
    if args.limit:
        log.info("control-design: searching the limit (two families, two fused depths)")
        doc["limit"] = limit(cfg, bounds=tuple(bounds))
    if extra:
        c = cfg.central
        here = {"r_u_mA2": c.lqi_r_u_mA2, "q_z_mm2s2": c.lqi_q_z_mm2s2, "kf_q_mm2": c.lqi_kf_q_mm2}
        seeds = [2015 + i for i in range(args.confirm_seeds)]
        doc["confirmed"] = confirm(cfg, [here, *extra], seeds, cases)
    doc["settings"]["wall_s"] = round(time.monotonic() - t0, 1)
    Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    log.info("wrote %s (%.0f s)", args.json, time.monotonic() - t0)
    if args.markdown is not None:
        write_page(design_markdown(doc, source=str(args.json)), args.markdown)
    return 0
