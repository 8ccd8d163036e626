"""The demo report: figures computed from a recording against the simulated truth, and a plot.

Pure functions over the records of :func:`fusion_svc.recording.read_recording` (and the status
files), so they are tested on hand-made records. Definitions (the DESIGN.md report keys):

- ``fps.<sensor>``: track frames / time span of their capture stamps.
- ``detect_rate.<sensor>``: fraction of track frames with a face.
- ``rmse_mm.<sensor>``: RMS of the track's depth ``x[0]`` minus the true depth at its capture
  time, over the frames from the first ``tracking`` frame on.
- ``rmse_mm.fused``: RMS of central's ``est_mm`` minus the true depth at the command's send time,
  over commands in mode ``track``.
- ``fused_std_static_mm``: std of that fused error while the reference is constant and the head at
  rest: the first reference segment, from 5 s after the first command to the first step.
- ``settling_time_s``: after the first reference step, the time until the true depth enters and
  stays in ±``band_mm`` (default 1 mm) of the new reference until the next step; null if never.
- ``overshoot_mm``: largest excursion of the true depth past the new reference, in the step's
  direction (0 if none).
- ``steady_state_rms_mm``: RMS of true depth minus reference over the last 5 s before the second
  step (or the end).
- ``latency_ms.p50/p99``: camera capture → command applied at the actuator (its status).
- ``beam_hold_fraction``: fraction of commands with ``beam_hold``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import SENSORS

__all__ = ["Series", "world_samples", "series_from_records", "compute_metrics", "plot_report"]


class Series:
    """Arrays pulled out of a recording, by pipe (times are monotonic seconds)."""

    def __init__(self) -> None:
        self.truth_t = np.empty(0)
        self.truth_mm = np.empty(0)
        self.current_t = np.empty(0)
        self.current_mA = np.empty(0)
        self.tracks: dict[str, dict[str, np.ndarray]] = {}
        self.cmd: dict[str, np.ndarray] = {}

    def truth_at(self, t: np.ndarray) -> np.ndarray:
        """True depth at times ``t`` (linear interpolation of the world samples)."""
        if self.truth_t.size == 0:
            return np.full(np.shape(t), np.nan)
        return np.interp(t, self.truth_t, self.truth_mm)


def world_samples(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The recording's ``world`` frames (the simulated truth) with a finite time ``t`` (s) and
    true depth ``depth_mm`` (mm), sorted by time; any other is skipped."""
    out = []
    for r in records:
        w = r.get("frame") if r.get("pipe") == "world" else None
        try:
            t, d = float(w["t"]), float(w["depth_mm"])  # type: ignore[index]
        except (TypeError, KeyError, ValueError):
            continue
        if math.isfinite(t) and math.isfinite(d):
            out.append(w)
    out.sort(key=lambda w: float(w["t"]))
    return out


def series_from_records(records: list[dict[str, Any]]) -> Series:
    s = Series()
    world = world_samples(records)
    if world:
        s.truth_t = np.array([w["t"] for w in world])
        s.truth_mm = np.array([w["depth_mm"] for w in world])
        s.current_t = s.truth_t
        s.current_mA = np.array([w["inlet_mA"] - w["outlet_mA"] for w in world])
    for sensor in SENSORS:
        fr = [r["frame"] for r in records if r.get("pipe") == f"track.{sensor}"]
        if not fr:
            continue
        s.tracks[sensor] = {
            "t": np.array([f["t_capture"] for f in fr]),
            "d": np.array([f["x"][0] for f in fr]),
            "z": np.array([np.nan if f["z"] is None else f["z"] for f in fr]),
            "face": np.array([f["face"] is not None for f in fr]),
            "tracking": np.array([f["state"] == "tracking" for f in fr]),
        }
    cmds = [r["frame"] for r in records if r.get("pipe") == "command"]
    if cmds:
        s.cmd = {
            "t": np.array([c["t_send"] for c in cmds]),
            "t_capture": np.array([c["t_capture"] for c in cmds]),
            "u": np.array([c["u_mA"] for c in cmds]),
            "ref": np.array([c["ref_mm"] for c in cmds]),
            "est": np.array([c["est_mm"] for c in cmds]),
            "track": np.array([c["mode"] == "track" for c in cmds]),
            "beam_hold": np.array([bool(c["beam_hold"]) for c in cmds]),
        }
    return s


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def _steps(
    t: np.ndarray, ref: np.ndarray, min_step_mm: float = 0.5
) -> list[tuple[float, float, float]]:
    """Reference steps as (time, old ref, new ref)."""
    out = []
    for i in np.flatnonzero(np.abs(np.diff(ref)) >= min_step_mm):
        out.append((float(t[i + 1]), float(ref[i]), float(ref[i + 1])))
    return out


def compute_metrics(s: Series, *, band_mm: float = 1.0) -> dict[str, Any]:
    """The report's accuracy and control figures (the process figures are added by the demo)."""
    m: dict[str, Any] = {"fps": {}, "detect_rate": {}, "rmse_mm": {}}
    for sensor, tr in s.tracks.items():
        t = tr["t"]
        span = t[-1] - t[0] if t.size > 1 else 0.0
        m["fps"][sensor] = _r((t.size - 1) / span if span > 0 else None, 2)
        m["detect_rate"][sensor] = _r(float(np.mean(tr["face"])), 4)
        first = np.flatnonzero(tr["tracking"])
        sel = slice(first[0], None) if first.size else slice(0, 0)
        m["rmse_mm"][sensor] = _r(_rms(tr["d"][sel] - s.truth_at(t[sel])))
    c = s.cmd
    m.update(
        {
            "fused_std_static_mm": None,
            "settling_time_s": None,
            "overshoot_mm": None,
            "steady_state_rms_mm": None,
            "beam_hold_fraction": None,
        }
    )
    m["rmse_mm"]["fused"] = None
    if not c:
        return m
    err = c["est"] - s.truth_at(c["t"])
    m["rmse_mm"]["fused"] = _r(_rms(err[c["track"]]))
    m["beam_hold_fraction"] = _r(float(np.mean(c["beam_hold"])), 4)
    # reference steps only between 'track' commands: before the first fused estimate central
    # sends 'hold' with no reference yet (ref 0), which is no step
    tr = c["track"]
    steps = _steps(c["t"][tr], c["ref"][tr]) if np.count_nonzero(tr) > 1 else []
    t0 = c["t"][tr][0] if np.any(tr) else c["t"][0]
    t_first_step = steps[0][0] if steps else c["t"][-1]
    static = (c["t"] >= t0 + 5.0) & (c["t"] < t_first_step) & c["track"]
    if np.count_nonzero(static) > 10:
        m["fused_std_static_mm"] = _r(float(np.std(err[static])))
    if steps and s.truth_t.size:
        ts, old, new = steps[0]
        t_end = steps[1][0] if len(steps) > 1 else float(s.truth_t[-1])
        win = (s.truth_t >= ts) & (s.truth_t < t_end)
        tt, dd = s.truth_t[win], s.truth_mm[win]
        if tt.size:
            outside = np.flatnonzero(np.abs(dd - new) > band_mm)
            if outside.size == 0:
                m["settling_time_s"] = 0.0
            elif outside[-1] < tt.size - 1:
                m["settling_time_s"] = _r(float(tt[outside[-1] + 1] - ts))
            direction = math.copysign(1.0, new - old)
            m["overshoot_mm"] = _r(max(0.0, float(np.max(direction * (dd - new)))))
            last = tt >= t_end - 5.0
            m["steady_state_rms_mm"] = _r(_rms(dd[last] - new))
    return m


def plot_report(s: Series, path: str, *, title: str = "fusion-svc demo") -> None:
    """Truth, each local track, fused estimate and reference; valve current below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    starts = ([float(s.truth_t[0])] if s.truth_t.size else []) + [
        float(tr["t"][0]) for tr in s.tracks.values()
    ]
    t0 = min(starts) if starts else 0.0
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(11, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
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
    if s.truth_t.size:
        ax1.plot(
            s.truth_t - t0, s.truth_mm, lw=1.5, color="tab:green", alpha=0.7, label="truth (sim)"
        )
        ax2.plot(s.current_t - t0, s.current_mA, lw=1.0, label="valve current (inlet − outlet)")
    if s.cmd:
        ax2.plot(s.cmd["t"] - t0, s.cmd["u"], lw=0.8, alpha=0.7, label="commanded u")
    ax1.set_ylabel("head depth, mm (v2 optical axis)")
    ax1.invert_yaxis()
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(title)
    ax2.set_ylabel("mA")
    ax2.set_xlabel("time, s")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
