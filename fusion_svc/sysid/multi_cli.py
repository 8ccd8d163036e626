"""``fusion-svc sysid fit --runs DIR`` (or several ``--input``/``--output``): the several-run fit.

Writes ``OUT/fit.json`` (:func:`~.multifit.study`: every row, per-run and leave-one-run-out
figures; :func:`~.sign_evidence.sign_evidence`; :func:`~.fit_limits.fit_limits`, what the runs
allow any model of the current, under ``limits``), ``OUT/table.md`` (the rows as a table),
``OUT/summary.md`` (:func:`summary_markdown`: the leave-one-run-out medians under the three
offset conventions, and the limits) and ``OUT/model.toml`` (the chosen model,
resampled to ``--model-ts`` about an operating point: ``--op-current-mA``/``--op-depth-mm``,
by default the runs' own, the median over the runs of the mean current and depth over each
run's second half). With ``--doc PAGE``, ``summary.md`` also replaces the part of ``PAGE``
between the lines :data:`DOC_BEGIN` and :data:`DOC_END` (the page's own text stays as it is).

Example::

    fusion-svc sysid fit --runs ../shared/data/srs2015/closed_loop --out fit-testbed/
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from ..model import save_model
from .camera_noise import STATIC_LOGS
from .fit_limits import fit_limits
from .multifit import study, to_linear_model
from .multirun import MULTI_STRUCTURES, RunModel
from .runs_io import CLOSED_LOOP_TS, load_closed_loop, load_pairs
from .sign_evidence import sign_evidence

__all__ = [
    "DOC_BEGIN",
    "DOC_END",
    "fit_several",
    "table_markdown",
    "summary_markdown",
    "replace_section",
    "model_of_row",
]

#: the lines that enclose the generated part of a ``--doc`` page
DOC_BEGIN = "<!-- sysid fit --runs: generated from fit.json, do not edit -->"
DOC_END = "<!-- end of the generated part -->"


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
        f"(offset: first {doc['init_s']:g} s) | LOO sim fit % median (offset: training runs) "
        "|\n|" + "---|" * 12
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
            f"{_fmt(r['fit_sim_median'])} | {_fmt(r['fit_sim_init_median'])} | "
            f"{_fmt(r.get('fit_sim_train_median'))} |"
        )
    return "\n".join(lines) + "\n"


def _nl(row: dict) -> str:
    nl = row["model"]["nonlinearity"]
    return "—" if nl is None else f"{nl['dead_band_mA']:g}/{nl['saturation_mA']:g}/{nl['jump']:g}"


def _honest(row: dict) -> float:
    """The better of a row's two honest medians (offset from the start, from training)."""
    return max(row["fit_sim_init_median"], row.get("fit_sim_train_median", -math.inf))


def summary_markdown(doc: dict) -> str:
    """The leave-one-run-out medians per structure (three offsets) and ``doc['limits']``."""
    rows = doc["rows"]
    best = max(range(len(rows)), key=lambda i: rows[i]["fit_sim_median"])
    best_honest = max(range(len(rows)), key=lambda i: _honest(rows[i]))
    out = [
        f"{len(doc['runs'])} runs, each left out once. Offset of the run left out: *whole run* "
        "(one number from the run scored, MATLAB's `compare`), *first "
        f"{doc['init_s']:g} s* (from its start only), *training runs* (the mean of the other "
        "runs' offsets: nothing of the run's output). Only the last two are predictions of "
        "a run not seen.",
        "",
        "| structure | n | n_b | dead band/sat./jump mA | usable | whole run | "
        f"first {doc['init_s']:g} s | training runs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        mark = " **(chosen)**" if i == doc["chosen"] else ""
        out.append(
            f"| {r['structure']}{mark} | {r['order']} | {r['input_order']} | {_nl(r)} | "
            f"{'yes' if r['usable'] else 'no'} | {_fmt(r['fit_sim_median'])} | "
            f"{_fmt(r['fit_sim_init_median'])} | {_fmt(r.get('fit_sim_train_median'))} |"
        )
    b, h = rows[best], rows[best_honest]
    out += [
        "",
        f"Best median, offset from the whole run: {_fmt(b['fit_sim_median'])} % "
        f"({b['structure']} n={b['order']}); the chosen model's: "
        f"{_fmt(rows[doc['chosen']]['fit_sim_median'])} %. Best median with an honest "
        f"offset: {_fmt(_honest(h))} % "
        f"({h['structure']} n={h['order']} {_nl(h)}).",
    ]
    lim = doc.get("limits")
    if lim:
        st, cam = lim["settings"], lim["camera"]
        oe = "/".join(str(n) for n in st["oe_orders"])
        out += [
            "",
            "**What the runs allow** (`limits`, `fusion_svc/sysid/fit_limits.py`), per run, "
            "fit % on the whole run: OE of order "
            f"{oe} and a {st['fir_s']:g}-s FIR fitted *on that run itself* (an upper bound for "
            "any model of that class fitted elsewhere); an oracle exact up to "
            f"{st['late_s']:g} s that then holds the mean (`late_wander`); the fit left by the "
            f"static cameras' error averaged over {st['noise_avg_s']:g} s"
            + (f", {cam['fused_std_mm']:.2f} mm fused (`noise_floor`)" if cam else "")
            + ".",
            "",
            "| run | std y mm | std y after "
            f"{st['late_s']:g} s mm | std u after {st['late_s']:g} s mA | hf noise mm | "
            + " | ".join(f"OE{n} in sample" for n in st["oe_orders"])
            + f" | FIR {st['fir_s']:g} s in sample | late_wander | noise_floor |",
            "|---|" + "---|" * (7 + len(st["oe_orders"])),
        ]
        for name, r in lim["per_run"].items():
            oes = " | ".join(_fmt(r["oe_in_sample"][str(n)]) for n in st["oe_orders"])
            out.append(
                f"| {name} | {r['std_y_mm']:.2f} | {r['late_std_y_mm']:.2f} | "
                f"{r['late_std_u_mA']:.2f} | {r['hf_noise_mm']:.3f} | {oes} | "
                f"{_fmt(r['fir_in_sample'])} | {_fmt(r['late_wander'])} | "
                f"{_fmt(r.get('noise_floor'))} |"
            )
        m = lim["median"]
        oes = " | ".join(_fmt(m[f"oe{n}_in_sample"]) for n in st["oe_orders"])
        out.append(
            f"| **median** | | | | | {oes} | {_fmt(m['fir_in_sample'])} | "
            f"{_fmt(m['late_wander'])} | {_fmt(m.get('noise_floor'))} |"
        )
        out += [
            "",
            f"Median over the runs of the best in-sample linear fit (OE or FIR, per run): "
            f"{_fmt(m['best_in_sample'])} %.",
        ]
    return "\n".join(out) + "\n"


def replace_section(page: str, section: str) -> str:
    """``page`` with the lines between :data:`DOC_BEGIN` and :data:`DOC_END` replaced."""
    lines = page.splitlines(keepends=True)
    marks = [i for i, x in enumerate(lines) if x.strip() in (DOC_BEGIN, DOC_END)]
    found = [lines[i].strip() for i in marks]
    if found != [DOC_BEGIN, DOC_END]:
        raise ConfigError(
            f"--doc: expected one line {DOC_BEGIN!r} and then one {DOC_END!r}, found {found}"
        )
    a, b = marks
    return "".join(lines[: a + 1]) + "\n" + section + "\n" + "".join(lines[b:])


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
    logs = getattr(args, "noise_logs", None)
    if logs is not None:
        missing = [n for n in STATIC_LOGS.values() if not (Path(logs) / n).is_file()]
        if missing:
            raise ConfigError(
                f"--noise-logs {logs}: expected the static-target logs "
                f"{sorted(STATIC_LOGS.values())}, found none of {missing}"
            )
    if logs is None and args.runs:  # the data's layout: closed_loop/ beside sensor_logs/
        guess = Path(args.runs).parent / "sensor_logs" / "static"
        logs = str(guess) if guess.is_dir() else None
    say("limits: in-sample fits of every run, the late wander, the cameras' noise")
    doc["limits"] = fit_limits(runs, static_logs=None if logs is None else Path(logs))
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
    summary = summary_markdown(doc)
    (out / "summary.md").write_text(summary, encoding="utf-8")
    page = getattr(args, "doc", None)
    if page:
        p = Path(page)
        if not p.is_file():
            raise ConfigError(f"--doc {p}: expected an existing Markdown page, found none")
        p.write_text(replace_section(p.read_text(encoding="utf-8"), summary), encoding="utf-8")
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
