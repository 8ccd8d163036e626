"""``fusion-svc sysid fit --runs DIR`` (or several ``--input``/``--output``): the several-run fit.

Writes ``OUT/fit.json`` (:func:`~.multifit.study`: every row, per-run and leave-one-run-out
figures; :func:`~.sign_evidence.sign_evidence`), ``OUT/table.md`` (the same as a table) and
``OUT/model.toml`` (the chosen model,
resampled to ``--model-ts`` about an operating point: ``--op-current-mA``/``--op-depth-mm``,
by default the runs' own, the median over the runs of the mean current and depth over each
run's second half).

Example::

    fusion-svc sysid fit --runs ../shared/data/srs2015/closed_loop --out fit-testbed/
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from ..model import save_model
from .multifit import study, to_linear_model
from .multirun import MULTI_STRUCTURES, RunModel
from .runs_io import CLOSED_LOOP_TS, load_closed_loop, load_pairs
from .sign_evidence import sign_evidence

__all__ = ["fit_several", "table_markdown", "model_of_row"]


def model_of_row(row: dict) -> RunModel:
    """The :class:`RunModel` of one ``fit.json`` row."""
    from ..model import DeadBandSaturation

    m = row["model"]
    nl = m["nonlinearity"]
    return RunModel(
        structure=m["structure"],
        order=m["order"],
        a=np.asarray(m["a"]),
        b=np.asarray(m["b"]),
        c=np.asarray(m["c"]),
        offsets_mm=dict(m["offsets_mm"]),
        nonlinearity=None if nl is None else DeadBandSaturation(**nl),
        loss=m["loss_mm2"],
        ts=row["ts"],
    )


def _fmt(v: float | None, spec: str = ".1f") -> str:
    return "—" if v is None or not np.isfinite(v) else format(v, spec)


def table_markdown(doc: dict) -> str:
    """The rows of a ``fit.json`` as a Markdown table (the chosen one marked)."""
    head = (
        "| structure | n | n_b | dead band, saturation, jump | DC gain mm/mA (all runs) | "
        "per-run gain median [min, max] | τ s (all runs) | per-run τ median [min, max] | "
        "usable | LOO sim fit % median (offset: whole run) | LOO sim fit % median "
        f"(offset: first {doc['init_s']:g} s) |\n|" + "---|" * 11
    )
    lines = [head]
    for i, r in enumerate(doc["rows"]):
        m = r["model"]
        nl = m["nonlinearity"]
        nls = (
            "—"
            if nl is None
            else f"{nl['dead_band_mA']:g}, {nl['saturation_mA']:g}, {nl['jump']:g}"
        )
        g, t = r["per_run_dc_gain_mm_per_mA"], r["per_run_time_constant_s"]
        mark = " **(chosen)**" if i == doc["chosen"] else ""
        lines.append(
            f"| {r['structure']}{mark} | {r['order']} | {r['input_order']} | {nls} | "
            f"{m['dc_gain_mm_per_mA']:+.3f} | {_fmt(g['median'], '+.3f')} "
            f"[{_fmt(g['min'], '+.3f')}, {_fmt(g['max'], '+.3f')}] | "
            f"{_fmt(m['time_constant_s'])} | {_fmt(t['median'])} "
            f"[{_fmt(t['min'])}, {_fmt(t['max'])}] | {'yes' if r['usable'] else 'no'} | "
            f"{_fmt(r['fit_sim_median'])} | {_fmt(r['fit_sim_init_median'])} |"
        )
    return "\n".join(lines) + "\n"


def fit_several(args: argparse.Namespace, *, say: Callable[[str], None]) -> int:
    """The ``sysid fit`` of several runs (module docstring)."""
    if args.runs and args.input:
        raise ConfigError("sysid fit: give --runs DIR or --input/--output files, not both")
    ts = args.ts if args.ts is not None else (CLOSED_LOOP_TS if args.runs else None)
    if ts is None or not ts > 0:
        raise ConfigError(f"sysid fit: --ts expected a sample period > 0 s, found {args.ts!r}")
    if args.runs:
        runs = load_closed_loop(args.runs, ts=ts)
        source = f"{Path(args.runs).name}/ ({len(runs)} closed-loop runs)"
    else:
        runs = load_pairs(args.input, args.output or [], ts=ts)
        source = f"{len(runs)} input/output pairs"
    structures = args.structure or list(MULTI_STRUCTURES)
    bad = [s for s in structures if s not in MULTI_STRUCTURES]
    if bad:
        raise ConfigError(
            f"--structure: several runs take some of {', '.join(MULTI_STRUCTURES)}, found {bad}"
        )
    orders = args.orders or [1, 2, 3, 4]
    if any(not 1 <= n <= 6 for n in orders):
        raise ConfigError(f"--orders: several runs take orders 1..6, found {orders}")
    if not args.model_ts > 0:
        raise ConfigError(f"--model-ts: expected > 0 s, found {args.model_ts}")
    say(
        f"fitting {', '.join(structures)} × orders {orders}"
        + (f" + Hammerstein order {args.hammerstein_order}" if args.hammerstein_order else "")
        + f" on {len(runs)} runs ({sum(r.u.size for r in runs)} samples, Ts {ts:.4g} s), "
        "each left out once"
    )
    doc = study(
        runs,
        orders=orders,
        structures=structures,
        hammerstein_order=args.hammerstein_order,
        init_s=args.init_s,
        progress=say,
    )
    for r in doc["rows"]:
        r["ts"] = ts
    doc["sign_evidence"] = sign_evidence(runs)
    row = doc["rows"][doc["chosen"]]
    half = [slice(r.u.size // 2, None) for r in runs]
    op_u = float(np.median([r.u[h].mean() for r, h in zip(runs, half, strict=True)]))
    op_y = float(np.median([r.y[h].mean() for r, h in zip(runs, half, strict=True)]))
    doc["runs_operating_point"] = {"current_mA": op_u, "depth_mm": op_y}
    op_u = op_u if args.op_current_mA is None else float(args.op_current_mA)
    op_y = op_y if args.op_depth_mm is None else float(args.op_depth_mm)
    model = to_linear_model(
        model_of_row(row),
        ts=args.model_ts,
        op_current_mA=op_u,
        op_depth_mm=op_y,
        source=f"sysid fit --runs: {source}, {row['structure']} n={row['order']}",
    )
    doc["operating_point"] = {"current_mA": op_u, "depth_mm": op_y}
    doc["written_model"] = {
        "ts": args.model_ts,
        "dc_gain_mm_per_mA": 1000.0 * model.dc_gain_m_per_mA,
        "poles": [[float(p.real), float(p.imag)] for p in model.poles()],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fit.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    table = table_markdown(doc)
    (out / "table.md").write_text(table, encoding="utf-8")
    nl = row["model"]["nonlinearity"]
    extra = {"structure": row["structure"], "order": row["order"]}
    extra["fit_sim_loo_median"] = row["fit_sim_median"]
    if nl is not None:
        extra |= {f"fitted_{k}": float(v) for k, v in nl.items()}
    save_model(out / "model.toml", model, extra=extra)
    ev = doc["sign_evidence"]
    print(table)
    print(
        f"sign: the start's step gain is positive in {ev['positive_start_gain_runs']} of "
        f"{len(runs)} runs (median {ev['median']['start_gain_mm_per_mA']:+.3f} mm/mA); at "
        f"steady state the current moved with the depth by "
        f"{ev['median']['steady_du_dy_mA_per_mm']:+.2f} mA/mm (median)"
    )
    print(
        f"chosen: {row['structure']} n={row['order']}; operating point {op_u:.1f} mA, "
        f"{op_y:.2f} mm; wrote {out / 'fit.json'}, {out / 'table.md'}, {out / 'model.toml'}"
    )
    return 0
