"""The results page of ``fusion-svc bench control-design`` (:mod:`.control_design`), and the
issue's targets as that page judges them on the noise-free runs."""

from __future__ import annotations

from typing import Any

__all__ = ["TARGETS", "meets", "design_markdown"]


#: the issue's targets judged on the noise-free runs (``move`` fused-depth model)
TARGETS = {"settling_s": 6.0, "overshoot_mm": 0.5, "ss_offset_mm": 0.1}


def meets(row: dict[str, Any], fuser: str = "move") -> dict[str, bool]:
    """Per case of ``row`` (:func:`evaluate`), whether its noise-free run under ``fuser`` meets
    the issue's targets: |offset| ≤ 0.1 mm and stable everywhere; on ``step10`` settling ≤ 6 s
    and overshoot ≤ 0.5 mm; on ``patient_shift`` settling ≤ 6 s."""
    out = {}
    for key, m in row["cases"].items():
        case, f = key.split("/")
        if f != fuser:
            continue
        ok = m["stable"] and m["ss_offset_mm"] is not None and abs(m["ss_offset_mm"]) <= 0.1
        if case in ("step10", "patient_shift"):
            ok = ok and m["settling_s"] is not None and m["settling_s"] <= TARGETS["settling_s"]
        if case == "step10":
            ok = ok and m["overshoot_mm"] is not None and m["overshoot_mm"] <= 0.5
        out[case] = bool(ok)
    return out


def _c(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _slowest(row: dict[str, Any], plants: list[str]) -> str:
    """Per plant, the slower of its two fused-depth models' slowest time constants (∞:
    unstable)."""
    out = []
    for p in plants:
        vals = [v["slowest_s"] for k, v in row["linear"].items() if k.split("/")[0] == p]
        out.append("∞" if None in vals else f"{max(vals):.3g}")
    return " / ".join(out)


_MODE = ("natural_rad_s", "damping", "time_constant_s", "period_s")


def design_markdown(doc: dict[str, Any], *, source: str) -> str:
    """The page of one ``bench control-design`` document (``source``: its path)."""
    st = doc["settings"]
    out = [
        "# Results: `fusion-svc bench control-design`",
        "",
        f"Generated from `{source}` by `fusion-svc bench control-design --from-json {source} "
        "--markdown …`; do not edit by hand. `lqi` on the linear closed loop of the plants "
        f"{', '.join(st['plants'])} (one period of computation delay; the fused depth a "
        "constant-velocity Kalman filter at the `adaptive` fusion's quiet and moving process "
        f"noise {', '.join(f'{k} {v:g}' for k, v in st['fusion_q_mm2_s3'].items())} mm²/s³, "
        "one measurement of "
        f"{_c(st['r_eff_mm2'])} mm² per period), and noise-free runs of the bench's cases "
        "(real controller, limits, trajectory and plant). No camera noise: `bench control` "
        "judges the steady-state rms.",
        "",
        "## The loop's parts",
        "",
        "The slowest mode of each plant on its own and of the fused depth's filter (how fast it "
        "follows the head: at rest, moving), as continuous poles.",
        "",
        "| part | natural rad/s | damping | time constant s | period s |",
        "|---|---|---|---|---|",
        *(
            f"| {name} | " + " | ".join(_c(m[k]) for k in _MODE) + " |"
            for name, m in doc.get("parts", {}).items()
        ),
        "",
        "## What the plants allow",
        "",
        "Where each case's plant must hold the head at the end (the final set-point, less the "
        "patient's own move): the steady flow-equivalent current that takes, the range the "
        "valves give (saturation, driver limits), how far inside it that is, and the earliest "
        "a full command from rest brings the head into ±0.5 mm of it (no controller within "
        "the limits settles sooner).",
        "",
        "| case | plant target mm | steady flow mA | valves' range mA | headroom mA | reachable "
        "| earliest s |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in doc["reachable"].items():
        cells = [r["target_mm"], r["steady_flow_mA"], " … ".join(_c(v) for v in r["flow_range_mA"])]
        cells += [r["headroom_mA"], r["reachable"], r["earliest_in_band_s"]]
        out.append(f"| {name} | " + " | ".join(_c(v) for v in cells) + " |")
    cases = st["cases"]
    head = ["r_u", "q_z", "kf_q", "ff", "integrate", "stable"]
    head += ["slowest s: " + " / ".join(st["plants"]), "noise mm", "noise mA"]
    head += [f"{c} settle s / os mm / offset mm" for c in cases] + ["targets met"]
    out += [
        "",
        "## Trade-off: the weights",
        "",
        "Per setting: stable on every plant under both fused-depth models, per plant the "
        "slowest closed-loop time constant of the two (∞: unstable), the noise-only rms of "
        "the true depth and of the command (nominal plant, quiet fusion); per case (moving "
        "fusion) settling, overshoot and offset; the cases meeting the targets (settling "
        "≤ 6 s where asked, overshoot ≤ 0.5 mm on step10, |offset| ≤ 0.1 mm; in brackets "
        "where the linear loop is unstable on some plant, whatever the runs show). The first row "
        "is the configured setting; the next three the same weights integrating the estimate "
        "and with a feed-forward weight of 0.5 and 0.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in doc["rows"]:
        w, lin = row["weights"], row["linear"]["nominal/quiet"]
        cells = [w.get("r_u_mA2"), w.get("q_z_mm2s2"), w.get("kf_q_mm2"), w.get("ff_weight", 1.0)]
        cells += [w.get("integrate"), row["stable_all"], _slowest(row, st["plants"])]
        cells += [lin["noise_rms_true_mm"], lin["noise_rms_mA"]]
        for c in cases:
            m = row["cases"][f"{c}/move"]
            cells.append(
                " / ".join(_c(m[k]) for k in ("settling_s", "overshoot_mm", "ss_offset_mm"))
            )
        ok = meets(row)
        met = f"{sum(ok.values())}/{len(ok)}"
        cells.append(met if row["stable_all"] else f"({met}: the loop is unstable)")
        out.append("| " + " | ".join(_c(v) for v in cells) + " |")
    if doc.get("confirmed"):
        out += _confirmed_table(doc["confirmed"])
    if doc.get("limit"):
        out += _limit_table(doc["limit"], st["plants"])
    return "\n".join(out) + "\n"


def _limit_table(lim: dict[str, Any], plants: list[str]) -> list[str]:
    """The section of :func:`~fusion_svc.bench.control_limit.limit`'s search."""
    g, sh = lim["needed"]["gain_x0.3"], lim["needed"]["patient_shift"]
    head = ["noise bound mm / mA", "family", "fused depth", "worst ratio"]
    head += [f"{p}: 1/{g['error_mm'] / g['to_mm']:.0f} recovery s" for p in plants]
    head += [f"nominal: 1/{sh['error_mm'] / sh['to_mm']:.0f} recovery s"]
    head += ["noise mm", "noise mA", "settings", "tried"]
    out = [
        "",
        "## The limit: the fastest feedback found at the cameras' noise",
        "",
        "Beyond `lqi`'s weights: two controller families on the same linear loops, `lqi` over "
        "a wider grid (its estimator's `kf_r` also at the cameras' own per-period variance) and "
        "a PID with a filtered derivative, its gains optimised (Nelder–Mead from several "
        "starts; `fusion_svc/bench/control_limit.py`). Each under a lag-free fused depth (the "
        "true depth plus one white measurement per period of "
        f"{_c(lim['r_eff_mm2'])} mm²: all the two cameras tell, the best any fusion can give) "
        "and under the `adaptive` fusion's filter at rest. Per bound on the noise-only rms "
        "on the nominal plant (head mm / command mA; the target's 0.3 mm first, then looser "
        "ones: the trade-off), the best setting found within it: after the head moves by a step "
        "of its own, the last time its error is outside the fraction of the step the targets "
        f"ask — 1/{g['error_mm'] / g['to_mm']:.0f} within {_c(g['within_s'])} s on every plant "
        f"(`gain_x0.3`'s {_c(g['error_mm'])} mm to ≤ {_c(g['to_mm'])} mm before its offset "
        f"window), 1/{sh['error_mm'] / sh['to_mm']:.0f} within {_c(sh['within_s'])} s on the "
        "nominal plant (the patient's move). The worst ratio of a recovery time to its bound "
        "is what the search minimised: ≤ 1 would meet both. A search over two families, not a "
        "bound over every controller.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in lim["rows"]:
        bound = " / ".join(_c(v) for v in r["noise_bound"])
        if not r["found"]:
            cells = [bound, r["family"], r["fused"], "none within the noise bounds"]
            cells += ["–"] * (len(head) - 5) + [_c(r["tried"])]
        else:
            per = r["per_plant"]
            cells = [bound, r["family"], r["fused"], _c(r["worst_ratio"])]
            cells += [_c(per[p]["offset_s"]) for p in plants] + [_c(per["nominal"]["shift_s"])]
            cells += [_c(r["noise_rms_true_mm"]), _c(r["noise_rms_mA"])]
            cells += [", ".join(f"{k} {_c(v)}" for k, v in r["params"].items()), _c(r["tried"])]
        out.append("| " + " | ".join(cells) + " |")
    return out


_CONFIRM = ("settling_s", "overshoot_mm", "ss_rms_true_mm", "ss_offset_mm")


def _confirmed_table(rows: list[dict[str, Any]]) -> list[str]:
    cases = list(rows[0]["cases"])
    head = ["r_u", "q_z", "kf_q"] + [f"{c} settle s / os mm / rms mm / offset mm" for c in cases]
    out = [
        "",
        "## Confirmed with the cameras' noise",
        "",
        f"`bench control`'s runs (the cameras' noise, the real fusion and core) of the first row "
        f"and the settings given to `--confirm`, medians over the seeds {_c(rows[0]['seeds'])}; "
        "each setting's settling per seed in brackets.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in rows:
        w = row["weights"]
        cells = [_c(w.get(k)) for k in ("r_u_mA2", "q_z_mm2s2", "kf_q_mm2")]
        for c in cases:
            m = row["cases"][c]
            per = ", ".join(_c(v) for v in m["per_seed"]["settling_s"])
            cells.append(" / ".join(_c(m[k]) for k in _CONFIRM) + f" ({per})")
        out.append("| " + " | ".join(cells) + " |")
    return out
