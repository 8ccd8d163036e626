"""The report's picture (``report.png``): depth above, valve currents below, beam holds shaded.

Drawn from a :class:`fusion_svc.report.Series`, so it shows what the recording has: the true
depth only when the simulated truth was recorded, the applied currents from the sim's world
samples or else the ``actuator`` pipe, the commanded current from the ``command`` pipe.

Times are seconds since the first fused estimate (central's first ``track`` command), the clock
of central's ``--ref-script`` (the demo's reference steps on that clock: 30 s and 55 s in the
default 80 s demo, :func:`fusion_svc.demo.reference_script`); the recording starts earlier, at
negative times. A recording with no ``track`` command is drawn from its start. Depth is
distance from the v2 camera along its optical axis, so the axis is drawn inverted: up is the
head raised (closer to the camera)."""

from __future__ import annotations

import math
import re

import numpy as np

from .report import Series

__all__ = ["time_origin", "hold_intervals", "plot_report"]

#: at most this many beam-hold reasons get their own colour; the rest are "other"
_MAX_REASONS = 5
_HOLD_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:gray")


def time_origin(s: Series) -> tuple[float, str]:
    """(t0 monotonic s, what it is): the first fused estimate, else the recording's start."""
    if s.cmd and np.any(s.cmd["track"]):
        return float(s.cmd["t"][s.cmd["track"]][0]), "the first fused estimate"
    starts = [float(tr["t"][0]) for tr in s.tracks.values() if tr["t"].size]
    if s.truth_t.size:
        starts.append(float(s.truth_t[0]))
    if math.isfinite(s.t_start):
        starts.append(s.t_start)
    return (min(starts), "the recording's start") if starts else (0.0, "the recording's start")


def _short(reason: str) -> str:
    """A reason as a legend label: the text before its details in parentheses, numbers as
    '#', at most 48 characters."""
    r = reason.split(" (", 1)[0].strip()
    r = re.sub(r"[-+]?\d+(\.\d+)?", "#", r) or "reason not recorded"
    return r if len(r) <= 48 else r[:47] + "…"


def hold_intervals(s: Series) -> list[tuple[float, float, str]]:
    """Beam-hold intervals (start s, end s, reason label; monotonic times) from the commands'
    ``beam_hold``; the reason is the most frequent one recorded within the interval (beam
    frames, else central's status samples), ``reason not recorded`` when none was."""
    if not s.cmd:
        return []
    t, hold = s.cmd["t"], s.cmd["beam_hold"]
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], hold.astype(int), [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        t_a, t_b = float(t[a]), float(t[min(b, t.size - 1)])
        seen: dict[str, int] = {}
        for tr, reason in s.hold_reasons:
            if t_a - 0.5 <= tr <= t_b + 0.5:
                key = _short(reason)
                seen[key] = seen.get(key, 0) + 1
        label = max(seen, key=seen.__getitem__) if seen else "reason not recorded"
        out.append((t_a, t_b, label))
    return out


def plot_report(s: Series, path: str, *, title: str = "fusion-svc run") -> None:
    """Depth (truth, each local track, fused, reference) above; applied inlet and outlet
    currents and the commanded current below; beam holds shaded on both, reason in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0, origin = time_origin(s)
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(11, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    for sensor, tr in s.tracks.items():
        ax1.plot(tr["t"] - t0, tr["d"], lw=0.7, alpha=0.8, label=f"track {sensor}")
    if s.cmd:  # hold commands before the first estimate carry no estimate or reference
        tr = s.cmd["track"]
        est = np.where(tr, s.cmd["est"], np.nan)
        ref = np.where(tr, s.cmd["ref"], np.nan)
        ax1.plot(s.cmd["t"] - t0, est, lw=1.2, color="k", label="fused (central)")
        ax1.step(
            s.cmd["t"] - t0, ref, where="post", lw=1.2, ls="--", color="tab:red", label="reference"
        )
    if s.has_truth:
        ax1.plot(
            s.truth_t - t0, s.truth_mm, lw=1.5, color="tab:green", alpha=0.7, label="truth (sim)"
        )
    if s.valves:
        src = "sim plant" if s.valves_from == "sim" else "actuator"
        ax2.step(
            s.valves["t"] - t0, s.valves["inlet"], where="post", lw=1.2, color="tab:blue",
            label=f"inlet applied ({src})",
        )  # fmt: skip
        ax2.step(
            s.valves["t"] - t0, -s.valves["outlet"], where="post", lw=1.2, color="tab:orange",
            label=f"outlet applied ({src}), drawn negative",
        )  # fmt: skip
    if s.cmd:
        ax2.step(
            s.cmd["t"] - t0, s.cmd["u"], where="post", lw=0.9, ls="--", color="k", alpha=0.8,
            label="commanded u (+ inlet, − outlet)",
        )  # fmt: skip
    colours: dict[str, str] = {}  # reason label → colour; beyond _MAX_REASONS: "other"
    for a, b, reason in hold_intervals(s):
        if reason not in colours and len(colours) >= _MAX_REASONS:
            reason = "other"
        labelled = reason in colours
        colour = colours.setdefault(reason, _HOLD_COLOURS[min(len(colours), _MAX_REASONS)])
        for ax in (ax1, ax2):
            ax.axvspan(
                a - t0, b - t0, color=colour, alpha=0.12, lw=0,
                label=None if labelled or ax is ax2 else f"beam hold: {reason}",
            )  # fmt: skip
    ax1.set_ylabel("head depth, mm (v2 optical axis; ↑ head raised)")
    ax1.invert_yaxis()
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(title)
    ax2.set_ylabel("valve current, mA")
    ax2.set_xlabel(f"time since {origin}, s")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
