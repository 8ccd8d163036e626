"""The live model behind the page: tap lines in, 60 s of series and the beam permit out.

Pure logic (STYLE rule 3): :class:`LiveModel` takes tap lines (the JSON maps of
:func:`fusion_svc.wire.to_json_dict`, or the ``beam`` / ``actuator`` frames of DESIGN.md) with
the monotonic time they were read, and keeps, per series, the samples of the last
``history_s`` seconds:

==============  ===================================  ========================================
series          from                                 columns
==============  ===================================  ========================================
``xbox360``     ``tap/track.xbox360``                t_capture s, d mm, σ_d mm (√P₀₀)
``kinect_v2``   ``tap/track.kinect_v2``              t_capture s, d mm, σ_d mm
``cmd``         ``tap/command``                      t_send s, ref mm, est mm, u mA, σ mm
``act``         ``tap/actuator`` (issue 8)           t_send s, inlet mA, outlet mA (applied)
``world``       the sim world (when it runs)         t s, true depth mm, inlet mA, outlet mA
==============  ===================================  ========================================

``σ`` on ``cmd`` is the fused standard deviation √P₀₀ from central's status file (rewritten
once a second; the command frame does not carry it), so the page's ±2σ band moves in 1 s
steps. Times are monotonic seconds (one clock on one host); the page gets wall times.

The beam permit as shown (:func:`permit_view`) is a display, not the interlock: from the
``beam`` tap when it carries frames, else from the command's ``beam_hold``; a view older than
:data:`FRESH_S` shows the beam held with that reason. Bad lines are counted, never raised.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

__all__ = ["SERIES", "FRESH_S", "LiveModel", "permit_view"]

#: series name → column names (the first is the time)
SERIES: dict[str, tuple[str, ...]] = {
    "xbox360": ("t", "d", "std"),
    "kinect_v2": ("t", "d", "std"),
    "cmd": ("t", "ref", "est", "u", "std"),
    "act": ("t", "inlet", "outlet"),
    "world": ("t", "depth", "inlet", "outlet"),
}
#: a beam or command frame older than this (s) no longer shows a permit
FRESH_S = 0.25
#: a gap between two beam-state frames longer than this (s) is not counted as held time
_MAX_DT_S = 0.5


def _f(v: Any) -> float:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"expected a finite number, found {v!r}")
    return f


def _depth(v: Any) -> float:
    """A depth for the chart; 0 (central's "none yet", e.g. the hold it sends while stopping
    before its first estimate) is a gap (NaN), not a point at 0 mm."""
    f = _f(v)
    return f if f > 0 else math.nan


def permit_view(
    beam: dict[str, Any] | None, cmd: dict[str, Any] | None, now: float, *, reason: str = ""
) -> dict[str, Any]:
    """The permit as the page shows it.

    Parameters
    ----------
    beam : the newest ``beam`` frame seen (or None)
    cmd : the newest ``command`` frame seen (or None)
    now : float, s, monotonic
    reason : central's hold reason from its status file (shown with a command's hold)

    Returns
    -------
    ``{"permit": True | False | None, "reason": str, "source": "beam" | "command" | None,
    "age_s": float | None}``; ``permit`` None: nothing to show (no beam, no command seen).
    """
    for src, frame in (("beam", beam), ("command", cmd)):
        if frame is None:
            continue
        age = now - float(frame["t_send"])
        if src == "beam" and age > 2.0 and cmd is not None:
            continue  # the beam pipe went quiet: fall back to the command while it runs
        if age > FRESH_S:
            return {
                "permit": False,
                "reason": f"no {src} frame for {age:.1f} s",
                "source": src,
                "age_s": round(age, 3),
            }
        if src == "beam":  # reason: the hold's code; detail (where given): its words
            permit, why = bool(frame["permit"]), str(frame.get("reason", ""))
            if frame.get("detail"):
                why = f"{why}: {frame['detail']}"
        else:
            permit, why = not bool(frame["beam_hold"]), reason
        return {
            "permit": permit,
            "reason": "" if permit else (why or "held"),
            "source": src,
            "age_s": round(age, 3),
        }
    return {"permit": None, "reason": "no beam or command frame yet", "source": None, "age_s": None}


class LiveModel:
    """The series and the latest frames, fed tap lines.

    Parameters
    ----------
    history_s : float, s, how much history is kept (the page shows 60 s)
    on_latency : called with each command's capture → send latency, s (the metrics)
    on_event : called with ``(level, text)`` when the mode, the beam's reason or the
        actuator's state changes
    """

    def __init__(
        self,
        *,
        history_s: float = 60.0,
        on_latency: Callable[[float], None] | None = None,
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        self.history_s = history_s
        self.history: dict[str, deque[tuple[float, ...]]] = {k: deque() for k in SERIES}
        self.fresh: dict[str, list[tuple[float, ...]]] = {k: [] for k in SERIES}
        self.last: dict[str, dict[str, Any]] = {}
        self.bad_lines = 0
        self.last_error = ""
        self.fused_std: float | None = None
        self.beam_held_s = 0.0
        self._held_from: tuple[float, bool] | None = None
        self._on_latency = on_latency
        self._on_event = on_event

    # ------------------------------------------------------------ in
    def ingest(self, pipe: str, line: dict[str, Any], now: float) -> None:
        """One tap line from ``pipe`` read at ``now`` (monotonic s); a bad one is counted."""
        try:
            self._ingest(pipe, line, now)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            self.bad_lines += 1
            self.last_error = f"{pipe}: {type(exc).__name__}: {exc}"

    def _ingest(self, pipe: str, m: dict[str, Any], now: float) -> None:
        if pipe.startswith("track."):
            sensor = str(m["sensor"])
            if sensor not in SERIES or pipe != f"track.{sensor}":
                raise ValueError(f"expected sensor {pipe[6:]!r}, found {sensor!r}")
            d, var = _f(m["x"][0]), _f(m["P"][0][0])
            self._add(sensor, (_f(m["t_capture"]), d, math.sqrt(max(var, 0.0))))
            self.last[pipe] = m
        elif pipe == "command":
            t = _f(m["t_send"])
            std = math.nan if self.fused_std is None else self.fused_std
            ref, est = _depth(m["ref_mm"]), _depth(m["est_mm"])
            self._add("cmd", (t, ref, est, _f(m["u_mA"]), std))
            before = self.last.get("command")
            if before is None or before.get("mode") != m.get("mode"):
                self._event("info" if m.get("mode") == "track" else "warn", f"mode {m['mode']}")
            if self._on_latency is not None and "t_capture" in m:
                self._on_latency(t - _f(m["t_capture"]))
            self.last["command"] = m
            if "beam" not in self.last or now - float(self.last["beam"]["t_send"]) > 2.0:
                self._held(t, bool(m["beam_hold"]))
        elif pipe == "beam":
            t, permit = _f(m["t_send"]), m["permit"]
            if not isinstance(permit, bool):
                raise TypeError(f"beam permit: expected a bool, found {permit!r}")
            before = self.last.get("beam")
            if before is None or before.get("reason") != m.get("reason"):
                why = m.get("reason") or "all clear"
                state = "permit" if permit else "hold"
                self._event("info" if permit else "warn", f"beam {state}: {why}")
            self.last["beam"] = m
            self._held(t, not permit)
        elif pipe == "actuator":
            self._add("act", (_f(m["t_send"]), _f(m["inlet_mA"]), _f(m["outlet_mA"])))
            before = self.last.get("actuator")
            if before is None or before.get("state") != m.get("state"):
                lvl = "info" if m.get("state") == "track" else "warn"
                self._event(lvl, f"actuator {m.get('state')} {m.get('reason') or ''}".strip())
            self.last["actuator"] = m
        else:
            raise ValueError(f"unknown pipe {pipe!r}")

    def world(self, t: float, depth_mm: float, inlet_mA: float, outlet_mA: float) -> None:
        """One sample of the sim world (times monotonic s); repeated times are skipped."""
        h = self.history["world"]
        if h and h[-1][0] == t:
            return
        self._add("world", (t, depth_mm, inlet_mA, outlet_mA))

    def _add(self, series: str, sample: tuple[float, ...]) -> None:
        self.history[series].append(sample)
        self.fresh[series].append(sample)

    def _held(self, t: float, held: bool) -> None:
        """Integrate the time the beam was held (beam frames, else the command's flag)."""
        prev = self._held_from
        if prev is not None and prev[1]:
            dt = t - prev[0]
            if 0 < dt <= _MAX_DT_S:
                self.beam_held_s += dt
        self._held_from = (t, held)

    def _event(self, level: str, text: str) -> None:
        if self._on_event is not None:
            self._on_event(level, text)

    # ------------------------------------------------------------ out
    def trim(self, now: float) -> None:
        """Forget samples older than ``history_s`` (by each sample's own time)."""
        cut = now - self.history_s
        for h in self.history.values():
            while h and h[0][0] < cut:
                h.popleft()

    def take_fresh(self, to_wall: float) -> dict[str, list[list[float | None]]]:
        """The samples added since the last call, columnar, times + ``to_wall`` (wall s)."""
        out = {k: _columns(v, to_wall) for k, v in self.fresh.items() if v}
        for v in self.fresh.values():
            v.clear()
        return out

    def snapshot(self, to_wall: float) -> dict[str, list[list[float | None]]]:
        """The whole history, columnar, as :meth:`take_fresh`."""
        return {k: _columns(list(v), to_wall) for k, v in self.history.items() if v}

    def clear(self) -> None:
        """Drop everything (the taps were closed: the history has a hole)."""
        for h in self.history.values():
            h.clear()
        for v in self.fresh.values():
            v.clear()
        self.last.clear()
        self._held_from = None


def _columns(samples: list[tuple[float, ...]], to_wall: float) -> list[list[float | None]]:
    cols = [list(c) for c in zip(*samples, strict=True)]
    cols[0] = [round(t + to_wall, 3) for t in cols[0]]
    for c in cols[1:]:
        c[:] = [None if math.isnan(v) else round(v, 3) for v in c]
    return cols
