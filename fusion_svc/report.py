"""The run report: figures computed from any recording (simulated or real testbed).

Pure functions over the records of :func:`fusion_svc.recording.read_recording`, so they are
tested on hand-made records; :func:`build_report` is what ``fusion-svc report`` and ``demo``
write as ``report.json`` (every key, with its unit, in ``docs/report.md``). Definitions:

- ``fps.<sensor>``: track frames / time span of their capture stamps.
- ``detect_rate.<sensor>``: fraction of track frames with a face.
- ``rmse_mm.<sensor>``: RMS of the track's depth ``x[0]`` minus the true depth at its capture
  time, over the frames from the first ``tracking`` frame on (null without truth).
- ``rmse_mm.fused``: RMS of central's ``est_mm`` minus the true depth at the command's send time,
  over commands in mode ``track`` (null without truth).
- ``fused_std_static_mm``: std of that fused error (without truth: of ``est_mm`` itself, the head
  assumed still) while the reference is constant and the head at rest: the first reference
  segment, from 5 s after the first ``track`` command to the first step.
- ``settling_time_s``: after the first reference step, the time until the depth enters and
  stays in ±``band_mm`` (default 1 mm) of the new reference until the next step; null if never.
- ``overshoot_mm``: largest excursion of the depth past the new reference, in the step's
  direction (0 if none).
- ``steady_state_rms_mm``: RMS of depth minus reference over the last 5 s before the second
  step (or the end).
- The three control figures use the true depth when the recording has it, else central's fused
  estimate (``control_depth`` says which: ``truth`` | ``fused``).
- ``beam_hold_fraction``: fraction of commands with ``beam_hold``.
- From the ``status`` records (:mod:`fusion_svc.status_sample`): ``latency_ms.p50/p99``
  (camera capture → command applied, the actuator's last status), ``cpu_percent.<process>``
  (mean of the samples), ``rss_mb.<process>`` (largest sample), ``restarts.<process>`` (the
  supervisor's count, else the pid changes seen), ``frames_dropped.<pipe>`` (the writer's
  count of frames dropped on a full pipe).

Pipes and record kinds this module does not know are counted in ``records`` and otherwise
ignored; a record with a missing or ill-typed key is skipped and counted in ``skipped``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = [
    "Series",
    "world_samples",
    "series_from_records",
    "compute_metrics",
    "status_samples",
    "process_figures",
    "build_report",
]

#: pipe → (the process writing it, its status key counting frames dropped on a full pipe);
#: a track pipe ``track.<sensor>`` is written by ``tracker.<sensor>`` (key ``dropped``)
DROP_COUNTERS: dict[str, tuple[str, str]] = {
    "command": ("central", "commands_dropped"),
    "beam": ("central", "beam_dropped"),
    "actuator": ("actuator", "frames_dropped"),
}


class Series:
    """Arrays pulled out of a recording, by pipe (times are monotonic seconds)."""

    def __init__(self) -> None:
        self.truth_t = np.empty(0)
        self.truth_mm = np.empty(0)
        #: valve currents applied (mA): the sim's world samples, else the actuator pipe
        self.valves: dict[str, np.ndarray] = {}
        self.valves_from = ""
        self.tracks: dict[str, dict[str, np.ndarray]] = {}
        self.cmd: dict[str, np.ndarray] = {}
        #: (t, reason) of the beam hold reasons seen: beam frames, else central's status
        self.hold_reasons: list[tuple[float, str]] = []
        #: records skipped for a missing or ill-typed key, by pipe
        self.skipped: dict[str, int] = {}
        self.t_start = math.nan

    @property
    def has_truth(self) -> bool:
        return self.truth_t.size > 0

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


def _num(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"expected a number, found {v!r}")
    return float(v)


def _rows(records, pipe_ok, row, skipped: dict[str, int]) -> list[tuple]:
    """``row(frame)`` for each record whose pipe passes ``pipe_ok``; bad ones counted."""
    out = []
    for r in records:
        pipe = r.get("pipe")
        if not isinstance(pipe, str) or not pipe_ok(pipe):
            continue
        try:
            out.append((pipe, row(r["frame"])))
        except (TypeError, KeyError, IndexError, ValueError):
            skipped[pipe] = skipped.get(pipe, 0) + 1
    return out


def series_from_records(records: list[dict[str, Any]]) -> Series:
    s = Series()
    t_rx = [r.get("t_rx") for r in records]
    t_rx = [t for t in t_rx if isinstance(t, (int, float)) and math.isfinite(t)]
    s.t_start = float(min(t_rx)) if t_rx else math.nan
    world = world_samples(records)
    if world:
        s.truth_t = np.array([w["t"] for w in world], float)
        s.truth_mm = np.array([w["depth_mm"] for w in world], float)
        s.valves = {
            "t": s.truth_t,
            "inlet": np.array([float(w.get("inlet_mA", np.nan)) for w in world]),
            "outlet": np.array([float(w.get("outlet_mA", np.nan)) for w in world]),
        }
        s.valves_from = "sim"
    tracks = _rows(
        records,
        lambda p: p.startswith("track."),
        lambda f: (
            _num(f["t_capture"]),
            _num(f["x"][0]),
            f["face"] is not None,
            f["state"] == "tracking",
        ),
        s.skipped,
    )
    for pipe in dict.fromkeys(p for p, _ in tracks):
        rows = np.array([v for p, v in tracks if p == pipe], float).reshape(-1, 4)
        s.tracks[pipe.split(".", 1)[1]] = {
            "t": rows[:, 0],
            "d": rows[:, 1],
            "face": rows[:, 2] > 0,
            "tracking": rows[:, 3] > 0,
        }
    cmds = _rows(
        records,
        lambda p: p == "command",
        lambda f: (
            _num(f["t_send"]),
            _num(f["t_capture"]),
            _num(f["u_mA"]),
            _num(f["ref_mm"]),
            _num(f["est_mm"]),
            f["mode"] == "track",
            bool(f["beam_hold"]),
        ),
        s.skipped,
    )
    if cmds:
        c = np.array([v for _, v in cmds], float)
        s.cmd = dict(
            zip(("t", "t_capture", "u", "ref", "est"), c[:, :5].T, strict=True),
            track=c[:, 5] > 0,
            beam_hold=c[:, 6] > 0,
        )
    if not s.valves:  # a real testbed: the currents the actuator says it applied
        act = _rows(
            records,
            lambda p: p == "actuator",
            lambda f: (_num(f["t_send"]), _num(f["inlet_mA"]), _num(f["outlet_mA"])),
            s.skipped,
        )
        if act:
            a = np.array([v for _, v in act], float)
            s.valves = {"t": a[:, 0], "inlet": a[:, 1], "outlet": a[:, 2]}
            s.valves_from = "actuator"
    beam = _rows(
        records,
        lambda p: p == "beam",
        lambda f: (_num(f["t_send"]), str(f["reason"]) if not f["permit"] else ""),
        s.skipped,
    )
    if beam:
        s.hold_reasons = [v for _, v in beam if v[1]]
    else:
        s.hold_reasons = [
            (t, str(doc.get("reason") or ""))
            for t, name, doc, _, _ in status_samples(records)
            if name == "central" and doc.get("beam_hold") and doc.get("reason")
        ]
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
    """The report's accuracy and control figures (see the module docstring)."""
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
            "control_depth": "truth" if s.has_truth else ("fused" if c else None),
            "beam_hold_fraction": None,
        }
    )
    m["rmse_mm"]["fused"] = None
    if not c:
        return m
    tr = c["track"]
    err = c["est"] - s.truth_at(c["t"]) if s.has_truth else c["est"]
    m["rmse_mm"]["fused"] = _r(_rms(err[tr])) if s.has_truth else None
    m["beam_hold_fraction"] = _r(float(np.mean(c["beam_hold"])), 4)
    # reference steps only between 'track' commands: before the first fused estimate central
    # sends 'hold' with no reference yet (ref 0), which is no step
    steps = _steps(c["t"][tr], c["ref"][tr]) if np.count_nonzero(tr) > 1 else []
    t0 = c["t"][tr][0] if np.any(tr) else c["t"][0]
    t_first_step = steps[0][0] if steps else c["t"][-1]
    static = (c["t"] >= t0 + 5.0) & (c["t"] < t_first_step) & tr
    if np.count_nonzero(static) > 10:
        m["fused_std_static_mm"] = _r(float(np.std(err[static])))
    # the depth the control figures judge: the truth, else the fused estimate
    if s.has_truth:
        dt, dd_all = s.truth_t, s.truth_mm
    else:
        dt, dd_all = c["t"][tr], c["est"][tr]
    if steps and dt.size:
        ts, old, new = steps[0]
        t_end = steps[1][0] if len(steps) > 1 else float(dt[-1])
        win = (dt >= ts) & (dt < t_end)
        tt, dd = dt[win], dd_all[win]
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


# ---------------------------------------------------------------- process figures


def status_samples(
    records: list[dict[str, Any]],
) -> list[tuple[float, str, dict[str, Any], float | None, float | None]]:
    """The ``status`` records as (t_rx s, process, status document, cpu %, rss MiB), in
    recording order; a record whose document is not a JSON object is skipped."""
    out = []
    for r in records:
        f = r.get("frame") if r.get("pipe") == "status" else None
        if not isinstance(f, dict):
            continue
        try:
            doc = json.loads(f["doc"])
            t = _num(r["t_rx"])
            name = f["name"]
        except (KeyError, TypeError, ValueError):
            continue
        if not isinstance(doc, dict) or not isinstance(name, str):
            continue
        cpu, rss = f.get("cpu_percent"), f.get("rss_mb")
        cpu = float(cpu) if isinstance(cpu, (int, float)) and not isinstance(cpu, bool) else None
        rss = float(rss) if isinstance(rss, (int, float)) and not isinstance(rss, bool) else None
        out.append((t, name, doc, cpu, rss))
    return out


def _int_or_none(v: Any) -> int | None:
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def process_figures(records: list[dict[str, Any]], pipes: list[str]) -> dict[str, Any]:
    """``controller`` (central's last status), ``latency_ms``, ``cpu_percent``, ``rss_mb``,
    ``restarts`` and ``frames_dropped`` (for ``pipes``) from the recording's status samples;
    empty maps / nulls without any."""
    samples = status_samples(records)
    last: dict[str, dict[str, Any]] = {}
    cpu: dict[str, list[float]] = {}
    rss: dict[str, float] = {}
    pids: dict[str, list[Any]] = {}
    for _, name, doc, c, m in samples:
        last[name] = doc
        if name == "supervisor":
            continue
        if c is not None:
            cpu.setdefault(name, []).append(c)
        if m is not None:
            rss[name] = max(rss.get(name, 0.0), m)
        pid = doc.get("pid")
        seen = pids.setdefault(name, [])
        if pid is not None and (not seen or seen[-1] != pid):
            seen.append(pid)
    lat = last.get("actuator", {}).get("latency_ms")
    lat = lat if isinstance(lat, dict) else {}
    sup = last.get("supervisor", {}).get("restarts")
    if isinstance(sup, dict):
        restarts = {n: _int_or_none(v) for n, v in sup.items()}
    else:  # no supervisor (systemd, or a process started alone): the pid changes seen
        restarts = {n: max(0, len(p) - 1) for n, p in pids.items()}
    dropped: dict[str, int | None] = {}
    for pipe in pipes:
        if pipe.startswith("track."):
            owner, key = "tracker." + pipe.split(".", 1)[1], "dropped"
        elif pipe in DROP_COUNTERS:
            owner, key = DROP_COUNTERS[pipe]
        else:
            continue
        dropped[pipe] = _int_or_none(last.get(owner, {}).get(key))
    controller = last.get("central", {}).get("controller")
    return {
        "controller": controller if isinstance(controller, str) else None,
        "latency_ms": {"p50": lat.get("p50"), "p99": lat.get("p99")},
        "cpu_percent": {n: round(sum(v) / len(v), 1) for n, v in cpu.items() if v},
        "rss_mb": {n: round(v, 1) for n, v in rss.items()},
        "restarts": restarts,
        "frames_dropped": dropped,
    }


def build_report(records: list[dict[str, Any]], *, band_mm: float = 1.0) -> dict[str, Any]:
    """Every ``report.json`` key from the records of a recording (docs/report.md)."""
    s = series_from_records(records)
    t_rx = [r.get("t_rx") for r in records]
    t_rx = [t for t in t_rx if isinstance(t, (int, float)) and math.isfinite(t)]
    counts: dict[str, int] = {}
    for r in records:
        k = str(r.get("pipe"))
        counts[k] = counts.get(k, 0) + 1
    pipes = [p for p in counts if p not in ("world", "status")]
    report: dict[str, Any] = {
        "duration_s": round(max(t_rx) - min(t_rx), 1) if t_rx else 0.0,
        "truth": "sim" if s.has_truth else None,
    }
    report |= compute_metrics(s, band_mm=band_mm)
    report |= process_figures(records, pipes)
    report["records"] = counts
    report["skipped"] = dict(s.skipped)
    return report
