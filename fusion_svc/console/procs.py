"""The process table (status files + psutil) and the events read from its changes.

Each process rewrites ``<fifo_dir>/status/<name>.json`` once a second
(:mod:`fusion_svc.status`); the supervisor's file holds the restart counts. A
:class:`ProcessTable` joins them with psutil's view of each pid without ever sleeping (CPU % is
measured between two refreshes, so the first refresh of a pid shows none), and
:func:`derive_events` turns the difference between two tables into the page's event lines:
restarts, state changes, holds and their reasons, refused frames and set-points.

A status file older than :data:`STALE_S` is shown as ``stale``: its process stopped writing it.
"""

from __future__ import annotations

import math
import os
import re
import time
from typing import Any

import psutil

from ..status import PROCESS_NAMES, read_status

__all__ = ["STALE_S", "ProcessTable", "derive_events", "refused_counts", "dropped_counts"]

#: a status file older than this (wall seconds) is stale
STALE_S = 3.0
#: the counter behind each process's rate when its file has no ``fps``
_RATE_KEYS = {"central": "ticks", "actuator": "commands_applied"}
_SKIP = ("supervisor",)
_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?")


def _sum(v: Any) -> int:
    if isinstance(v, dict):
        return sum(_sum(x) for x in v.values())
    return int(v) if isinstance(v, (int, float)) and math.isfinite(v) else 0


def dropped_counts(st: dict[str, Any]) -> dict[str, int]:
    """Frames a process dropped (pipe full), by pipe, from its status file."""
    out: dict[str, int] = {}
    if "dropped" in st:  # a tracker: its own track pipe
        out[f"track.{st.get('sensor', '?')}"] = _sum(st["dropped"])
    if "commands_dropped" in st:
        out["command"] = _sum(st["commands_dropped"])
    return out


def refused_counts(st: dict[str, Any]) -> dict[str, int]:
    """Frames a process refused, by reason, from its status file (each key it has)."""
    out: dict[str, int] = {}
    for key in (
        "rejected",
        "time_refused_frames",
        "foreign_frames",
        "late_frames",
        "commands_stale",
        "commands_future",
        "commands_out_of_order",
        "gated",
        "setpoints_refused",
    ):
        if key in st:
            out[key] = _sum(st[key])
    return out


class ProcessTable:
    """Reads the status files and psutil; one :meth:`refresh` per second while watched.

    Parameters
    ----------
    fifo_dir : the pipe directory
    """

    def __init__(self, fifo_dir: str | os.PathLike) -> None:
        self.fifo_dir = fifo_dir
        self._ps: dict[int, psutil.Process] = {}
        self._rate_prev: dict[str, tuple[float, float]] = {}
        self.files: dict[str, dict[str, Any]] = {}
        self.rows: dict[str, dict[str, Any]] = {}

    def refresh(self) -> dict[str, dict[str, Any]]:
        """Re-read everything; the table by process name (also kept in :attr:`rows`)."""
        self.files = read_status(self.fifo_dir)
        restarts = self.files.get("supervisor", {}).get("restarts", {})
        names = list(PROCESS_NAMES) + sorted(
            n for n in self.files if n not in PROCESS_NAMES and n not in _SKIP
        )
        wall = time.time()
        rows = {n: self._row(n, self.files.get(n), restarts, wall) for n in names}
        live = {r["pid"] for r in rows.values() if r["pid"] is not None}
        for pid in list(self._ps):
            if pid not in live:
                del self._ps[pid]
        self.rows = rows
        return rows

    def _row(
        self, name: str, st: dict[str, Any] | None, restarts: dict[str, Any], wall: float
    ) -> dict[str, Any]:
        row: dict[str, Any] = {
            "pid": None,
            "state": "absent",
            "fps": None,
            "cpu_percent": None,
            "rss_mb": None,
            "uptime_s": None,
            "restarts": int(restarts.get(name, 0) or 0),
            "dropped": None,
            "refused": None,
            "age_s": None,
        }
        if st is None:
            return row
        row["state"] = str(st.get("state", "unknown"))
        row["dropped"] = sum(dropped_counts(st).values())
        row["refused"] = sum(refused_counts(st).values())
        if isinstance(st.get("wall"), (int, float)):
            row["age_s"] = round(wall - st["wall"], 1)
            if row["age_s"] > STALE_S:
                row["state"] = f"stale ({row['state']})"
        row["fps"] = self._rate(name, st)
        pid = st.get("pid")
        if not isinstance(pid, int):
            return row
        row["pid"] = pid
        try:
            p = self._ps.get(pid)
            fresh = p is None
            if fresh:
                p = self._ps[pid] = psutil.Process(pid)
            with p.oneshot():
                cpu = p.cpu_percent(None)
                row["cpu_percent"] = None if fresh else round(cpu, 1)
                row["rss_mb"] = round(p.memory_info().rss / 2**20, 1)
                row["uptime_s"] = round(wall - p.create_time(), 1)
        except psutil.Error:
            self._ps.pop(pid, None)
            row["state"] = "dead"
        return row

    def _rate(self, name: str, st: dict[str, Any]) -> float | None:
        if isinstance(st.get("fps"), (int, float)):
            return round(float(st["fps"]), 1)
        key = _RATE_KEYS.get(name)
        count, t = st.get(key) if key else None, st.get("t_mono")
        if not (isinstance(count, (int, float)) and isinstance(t, (int, float))):
            return None
        prev = self._rate_prev.get(name)
        self._rate_prev[name] = (float(t), float(count))
        if prev is None or t <= prev[0] or count < prev[1]:
            return None
        return round((count - prev[1]) / (t - prev[0]), 1)


def _gist(reason: Any) -> str:
    """A hold reason without its numbers: a change of situation, not of figures."""
    return _NUMBER.sub("#", str(reason or ""))


def derive_events(
    prev: dict[str, dict[str, Any]],
    cur: dict[str, dict[str, Any]],
    prev_files: dict[str, dict[str, Any]],
    cur_files: dict[str, dict[str, Any]],
) -> list[tuple[str, str]]:
    """Events between two refreshes, as ``(level, text)``; level ``info`` | ``warn``.

    Parameters
    ----------
    prev, cur : two :attr:`ProcessTable.rows`
    prev_files, cur_files : the status files behind them (:attr:`ProcessTable.files`)
    """
    out: list[tuple[str, str]] = []
    if not prev:
        return out
    for name, row in cur.items():
        before = prev.get(name)
        if before is None:
            continue
        if row["restarts"] > before["restarts"]:
            out.append(("warn", f"{name} restarted (restart #{row['restarts']})"))
        elif before["pid"] is not None and row["pid"] not in (None, before["pid"]):
            out.append(("warn", f"{name}: new pid {row['pid']} (was {before['pid']})"))
        if row["state"] != before["state"]:
            lvl = "warn" if row["state"] in ("absent", "dead", "fault") else "info"
            out.append((lvl, f"{name}: {before['state']} → {row['state']}"))
        a = refused_counts(prev_files.get(name, {}))
        b = refused_counts(cur_files.get(name, {}))
        for key, n in b.items():
            if key == "setpoints_refused":
                continue
            if n > a.get(key, n):
                out.append(("warn", f"{name}: {n - a[key]} frame(s) refused ({key})"))
    c0, c1 = prev_files.get("central", {}), cur_files.get("central", {})
    if _gist(c1.get("reason")) != _gist(c0.get("reason")) and c1.get("reason"):
        out.append(("warn", f"central: {c1['reason']}"))
    elif c0.get("reason") and not c1.get("reason") and c1:
        out.append(("info", "central: all clear"))
    if _sum(c1.get("setpoints_refused")) > _sum(c0.get("setpoints_refused")):
        out.append(("warn", f"set-point refused: {c1.get('setpoint_last_refusal', '')}"))
    if _sum(c1.get("setpoints_accepted")) > _sum(c0.get("setpoints_accepted")):
        out.append(("info", f"set-point accepted: {c1.get('setpoint_last_mm')} mm"))
    return out
