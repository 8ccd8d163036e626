"""Results pages: the bench JSON written out as Markdown tables, never copied by hand.

``fusion-svc bench fusion --json OUT --markdown PAGE`` writes both from one run;
``fusion-svc bench fusion --from-json OUT --markdown PAGE`` writes the page again from a JSON
kept earlier (``docs/results/fusion.json`` → ``docs/results/fusion.md``). Code, README and
``docs/`` cite these pages instead of quoting their figures.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from ..errors import ConfigError

__all__ = [
    "table",
    "fusion_markdown",
    "control_markdown",
    "write_page",
    "page_from_json",
    "add_page_arguments",
    "page_only",
    "positive_int",
]

#: the scenario metrics, in the order of the tables, with their column heads
_METRICS = (
    ("rmse_mm", "RMSE mm"),
    ("rmse_ratio_vs_centralized", "× centralized"),
    ("nees_mean", "NEES mean"),
    ("nees_in_bounds", "in bounds"),
    ("nees_below", "too cautious"),
    ("nees_above", "too sure"),
    ("fused_std_mm", "std mm"),
    ("max_step_mm", "largest step mm"),
)


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.4g}"
    if isinstance(v, Mapping):
        return ", ".join(f"{k} {_cell(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return ", ".join(_cell(x) for x in v)
    return str(v).replace("|", "\\|")


def table(
    rows: Mapping[str, Mapping[str, Any]] | Iterable[Mapping[str, Any]],
    *,
    first: str = "",
    columns: Iterable[tuple[str, str]] | None = None,
) -> str:
    """A Markdown table of ``rows``: a mapping name → row (the name in a first column headed
    ``first``) or a list of rows; ``columns``: ``(key, head)`` pairs (default: every key, in
    first-seen order). A missing cell is '–'."""
    named = isinstance(rows, Mapping)
    items = list(rows.items()) if named else [(None, r) for r in rows]
    if columns is None:
        keys: dict[str, None] = {}
        for _, r in items:
            keys.update(dict.fromkeys(r))
        columns = [(k, k) for k in keys]
    columns = list(columns)
    head = ([first] if named else []) + [h for _, h in columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in items:
        cells = ([str(name)] if named else []) + [_cell(r.get(k)) for k, _ in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _skipped(v: Any) -> str | None:
    return v if isinstance(v, str) else None


def _scenarios(doc: Mapping[str, Any]) -> list[str]:
    out = [
        "## Fusion methods per scenario",
        "",
        "Pooled ticks of every Monte-Carlo run after the start-up; `in bounds`: fraction of "
        "ticks whose 2-dof NEES is inside the two-sided 95 % χ² bounds (`too cautious` "
        "below, `too sure` above); `std`: of the fused-depth error, per run, rms over runs; "
        f"default method: `{doc.get('default')}`.",
        "",
    ]
    for name, rows in doc["scenarios"].items():
        out += [f"### {name}", "", table(rows, first="method", columns=_METRICS), ""]
    return out


def _disagreement(
    d: Mapping[str, Any], title: str = "## Camera disagreement tests", sub: str = "###"
) -> list[str]:
    out = [
        title,
        "",
        f"A {d['bias_mm']:g} mm bias in one camera, {d['runs_per_camera']} runs per camera; "
        f"false alarms over {d['quiet_s']:g} s of a static head and {d['motion_runs']} "
        "motion runs.",
        "",
    ]
    rows = {}
    for name, r in d["tests"].items():
        row = {
            "false/min": r["false_episodes_per_min"],
            "held": r["false_hold_fraction"],
            "in motion": r["false_episodes_in_motion_runs"],
        }
        for s, v in r.items():
            if isinstance(v, Mapping) and "delay_median_s" in v:
                row |= {
                    f"{s} median s": v["delay_median_s"],
                    f"{s} p90 s": v["delay_p90_s"],
                    f"{s} ≤ 0.5 s": v["within_0_5_s"],
                    f"{s} named right": v.get("named_right"),
                    f"{s} up at onset": v["flag_up_at_onset"],
                }
        rows[name] = row
    out += [table(rows, first="test"), ""]
    if d.get("tradeoff"):
        out += [f"{sub} Trade-off", "", table(_flat_rows(d["tradeoff"])), ""]
    if d.get("bias_outcome"):
        bo = d["bias_outcome"]
        out += [
            f"{sub} What central does with a lasting bias",
            "",
            f"The bias lasts {_cell(bo.get('lasts_s'))} s; central's default fusion "
            f"`{bo.get('method')}` and test, through its own core.",
            "",
            table(
                {s: _flat(v) for s, v in bo.items() if isinstance(v, Mapping)},
                first="biased camera",
            ),
            "",
        ]
    if d.get("oracle"):
        out += _oracle(d["oracle"], f"{sub} The information limit (a test that knows the truth)")
    return out


def _flat(r: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """One level of nested mappings flattened into ``outer.inner`` keys."""
    out: dict[str, Any] = {}
    for k, v in r.items():
        if isinstance(v, Mapping) and not prefix:
            out |= _flat(v, f"{k}.")
        else:
            out[prefix + str(k)] = v
    return out


def _flat_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [_flat(r) for r in rows]


def _oracle(oracle: Mapping[str, Any], title: str) -> list[str]:
    out = [title, ""]
    for s, o in oracle.items():
        slow = o.get("slow")
        noise = f"R {_cell(o.get('R_mm2'))} mm²" + (
            f", slow {_cell(slow['var_mm2'])} mm² τ {_cell(slow['tau_s'])} s" if slow else ""
        )
        out += [f"{s} ({noise}):", ""]
        if o.get("cusum"):
            out += [table(o["cusum"]), ""]
        if o.get("window"):
            out += [table(o["window"]), ""]
    return out


def _recorded_noise(rn: Any) -> list[str]:
    out = ["## The real cameras' recorded noise", ""]
    if _skipped(rn):
        return out + [rn, ""]
    out += [
        "### The static-target logs and their fitted error models",
        "",
        table(
            {
                s: {"samples": v["samples"], "var mm²": v["var_mm2"]} | v["fit"]
                for s, v in rn["logs"].items()
            },
            first="camera",
        ),
        "",
        "The variance of the mean of n consecutive samples, measured and as white noise of "
        "the same variance would give it (mm²):",
        "",
    ]
    for s, v in rn["logs"].items():
        blocks = v.get("block_var_mm2", {})
        out += [f"{s}:", "", table({f"n = {n}": r for n, r in blocks.items()}, first="block"), ""]
    pairings = dict(rn["pairings"])
    if isinstance(rn.get("white"), Mapping):
        pairings["the simulator's white noise"] = rn["white"]
    for name, rows in pairings.items():
        out += [
            f"### Head at rest, {name}",
            "",
            f"{rows.get('runs')} runs; central's disagreement test flagged "
            f"{_cell(rows.get('disagreement_flags'))} times "
            f"({_cell(rows.get('disagreement_flags_per_min'))} a minute).",
            "",
            table(
                {m: r for m, r in rows.items() if isinstance(r, Mapping)},
                first="method",
                columns=_METRICS,
            ),
            "",
        ]
    df = rn.get("disagreement_fitted")
    if isinstance(df, Mapping):
        out += _disagreement(
            df | {"motion_runs": df.get("motion_runs", "the")},
            "### Disagreement tests on errors drawn from the fitted models",
            "####",
        )
    ff = rn.get("fusion_fitted")
    if isinstance(ff, Mapping):
        out += [
            "### Fusion on errors drawn from the fitted models",
            "",
            f"{ff.get('runs')} runs per scenario.",
            "",
        ]
        for sc, rows in ff.items():
            if isinstance(rows, Mapping):
                out += [f"{sc}:", "", table(rows, first="method", columns=_METRICS), ""]
    if rn.get("oracle"):
        out += _oracle(rn["oracle"], "### The information limit on the fitted models")
    return out


def fusion_markdown(doc: Mapping[str, Any], *, source: str) -> str:
    """The results page of one ``bench fusion`` JSON document (``source``: its path, named in
    the page)."""
    st = doc.get("settings", {})
    out = [
        "# Results: `fusion-svc bench fusion`",
        "",
        f"Generated from `{source}` by `fusion-svc bench fusion --from-json {source} "
        "--markdown …`; do not edit by hand. Seed "
        f"{st.get('seed')}, {st.get('mc_runs')} Monte-Carlo runs per scenario, control "
        f"period {st.get('ts_s')} s, trackers' σ_a² {st.get('sigma_a2')} mm²/s⁴, declared R "
        f"{_cell(st.get('R_filter_mm2'))} mm², simulated camera noise "
        f"{_cell(st.get('noise_var_mm2'))} mm².",
        "",
    ]
    out += _scenarios(doc)
    if doc.get("static_truth_nees"):
        out += [
            "## What a constant-velocity filter can claim on a head that does not move",
            "",
            table(doc["static_truth_nees"]),
            "",
        ]
    if isinstance(doc.get("disagreement"), Mapping):
        out += _disagreement(doc["disagreement"])
    if "recorded_noise" in doc:
        out += _recorded_noise(doc["recorded_noise"])
    for i, rec in enumerate(doc.get("recorded", [])):
        for part, rows in rec.items():
            out += [
                f"## Recording {i + 1}, {part}",
                "",
                table({m: r for m, r in rows.items() if isinstance(r, Mapping)}, first="method"),
                "",
            ]
    real = doc.get("real_data")
    out += ["## The real runs' logged tracks", ""]
    if _skipped(real) or real is None:
        out += [str(real), ""]
    else:
        out += [table({run: _flat(r) for run, r in real["runs"].items()}, first="run"), ""]
    cmd = doc.get("command_model")
    out += ["## Does the published model predict the real head's motion from the command?", ""]
    if _skipped(cmd) or cmd is None:
        out += [str(cmd), ""]
    else:
        for run, rows in cmd["runs"].items():
            out += [f"{run}:", "", table(rows), ""]
    return "\n".join(out).rstrip() + "\n"


#: the control bench's metrics, in the order of the tables, with their column heads
_CONTROL = (
    ("settling_s", "settling s"),
    ("overshoot_mm", "overshoot mm"),
    ("ss_rms_true_mm", "ss rms mm"),
    ("ss_offset_mm", "ss offset mm"),
    ("peak_mA", "peak mA"),
    ("max_du_mA_per_s", "max du mA/s"),
    ("beam_hold_fraction", "beam held"),
    ("stable", "stable"),
    ("hold_latency_ms", "hold latency ms"),
    ("false_holds_per_hour", "false holds/h"),
    ("model_gain", "gain adopted"),
    ("model_speed", "speed adopted"),
    ("shifts", "shifts taken"),
)


def control_markdown(doc: Mapping[str, Any], *, source: str) -> str:
    """The results page of one ``bench control`` JSON document (``source``: its path)."""
    st = doc.get("settings", {})
    out = [
        "# Results: `fusion-svc bench control`",
        "",
        f"Generated from `{source}` by `fusion-svc bench control --from-json {source} "
        "--markdown …`; do not edit by hand. Controllers "
        f"{_cell(st.get('controllers'))}, seeds {_cell(st.get('seeds'))} (medians over the "
        f"seeds; `settling`: into ±{_cell(st.get('settle_band_mm'))} mm of the final "
        "set-point and staying to the end"
        + (f", for at least {_cell(st['settle_stay_s'])} s" if "settle_stay_s" in st else "")
        + f", – when not within the run), fusion `{st.get('fusion')}`, "
        f"tolerance {_cell(st.get('tolerance_mm'))} mm, last {_cell(st.get('last_s'))} s for "
        f"the steady state; default controller `{doc.get('default')}`.",
        "",
    ]
    for part in st.get("partial_runs", []):  # cases rerun alone (bench control --update)
        out += [
            f"Rerun alone and merged in (`--cases … --update`): {_cell(part.get('cases'))}, "
            f"seeds {_cell(part.get('seeds'))}, controllers {_cell(part.get('controllers'))}.",
            "",
        ]
    for name, rows in doc.get("cases", {}).items():
        case = st.get("cases", {}).get(name, {})
        out += [f"## {name}", ""]
        if isinstance(rows, str):
            out += [rows, ""]
            continue
        if case:
            out += [
                f"Plant `{case.get('plant')}`, reference script "
                f"`{case.get('ref_script') or '—'}`, {_cell(case.get('duration_s'))} s.",
                "",
            ]
        left = sorted({n for r in rows.values() for n in r.get("unreachable") or []})
        if left:
            out += [
                "Medians over the runs whose final set-point the plant can hold; left out "
                "(beyond its travel or its valves' range: `settings.replay.runs.RUN.reachable`"
                f", their figures in `runs`): {', '.join(left)}.",
                "",
            ]
        present = [(k, h) for k, h in _CONTROL if any(k in r for r in rows.values())]
        out += [table(rows, first="controller", columns=present), ""]
    trade = doc.get("tradeoff")
    if isinstance(trade, Mapping):
        out += [
            "## Trade-off: `lqi`'s integral weight",
            "",
            "Medians over two seeds; each row is `lqi` with `central.lqi_q_z_mm2s2` set to "
            "`q_z_mm2s2`, everything else as configured.",
            "",
            table(trade.get("q_z", [])),
            "",
            "## Trade-off: the position hold's confidence factor",
            "",
            "`position_z`: the fused error must exceed the tolerance by that many of its "
            "standard deviations; latency on `patient_shift` (p90 over two seeds, and each), "
            "false holds per hour with the head at rest.",
            "",
            table(trade.get("position_z", [])),
            "",
        ]
        if trade.get("refit"):
            out += [
                "## Trade-off: `lqi`'s refit of the gain on a move",
                "",
                "Each row is `lqi` on one case with `central.lqi_refit_band` (0: off), "
                "`lqi_refit_window_s`, `lqi_shift_mm` (0: off) and `lqi_refit_speed` set, "
                "everything else as configured, over all of the bench's seeds (`runs`): the "
                "median settling (inf: not settled in some runs), the largest overshoot, the "
                "median and the largest |steady-state offset|, how many runs adopted a gain or "
                "a speed, how many shifts were taken in all, how many runs were unstable "
                "(`central/control/refit.py`).",
                "",
                table(trade["refit"]),
                "",
            ]
    plants = st.get("plants")
    if plants:
        out += ["## The plants", "", table(plants, first="plant"), ""]
    return "\n".join(out).rstrip() + "\n"


def write_page(text: str, page: Path) -> None:
    """Write a results page (its folder made if needed)."""
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(text)


def page_from_json(source: Path, page: Path, render: Callable[..., str], *, bench: str) -> None:
    """``--from-json SOURCE --markdown PAGE``: the page of a JSON document kept earlier.

    Raises ConfigError naming the file when it cannot be read or is not a ``bench`` document.
    """
    try:
        doc = json.loads(Path(source).read_text())
        text = render(doc, source=str(source))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(
            f"--from-json {source}: expected a bench {bench} JSON document, found "
            f"{type(exc).__name__}: {exc}"
        ) from None
    write_page(text, page)


def add_page_arguments(p: Any, page: str) -> None:
    """``--json OUT``, ``--markdown PAGE`` and ``--from-json IN`` of a bench that writes a
    results page (``page``: its usual path, for the help)."""
    p.add_argument(
        "--json", metavar="OUT", help="write the results here (required unless --from-json)"
    )
    p.add_argument(
        "--markdown",
        type=Path,
        metavar="PAGE",
        help=f"also write the results page (Markdown tables generated from the JSON, e.g. {page})",
    )
    p.add_argument(
        "--from-json",
        type=Path,
        metavar="IN",
        help="run nothing: write --markdown from this earlier --json file",
    )


def page_only(args: Any, render: Callable[..., str], *, bench: str) -> bool:
    """Handle ``--from-json`` (write the page, return True: nothing to run) or check that
    ``--json`` is given (False: run the bench). Raises ConfigError naming what is missing."""
    if args.from_json is not None:
        if args.markdown is None:
            raise ConfigError("--from-json: expected --markdown PAGE to write, found none")
        page_from_json(args.from_json, args.markdown, render, bench=bench)
        return True
    if args.json is None:
        raise ConfigError(
            f"bench {bench}: expected --json OUT (or --from-json IN --markdown PAGE), found neither"
        )
    return False


def positive_int(text: str) -> int:
    """An argparse type: a whole number ≥ 1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, found {text!r}")
    return n
