"""Status files (one per process, rewritten at 1 Hz) and the process table built from them.

Each process writes ``<fifo_dir>/status/<name>.json`` atomically (write + rename) at most once
a second: its pid, state, start time and counters. :func:`collect` joins those files with
psutil's view of each pid (CPU %, RSS, uptime) and with the supervisor's restart counts.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import psutil

__all__ = ["PROCESS_NAMES", "StatusWriter", "read_status", "collect", "status_dir", "write_atomic"]

log = logging.getLogger(__name__)

#: the processes of the set, as they appear in status output
PROCESS_NAMES = ("tracker.xbox360", "tracker.kinect_v2", "central", "actuator")


def status_dir(fifo_dir: str | os.PathLike) -> Path:
    """Directory of the status files in a pipe directory."""
    return Path(fifo_dir) / "status"


class StatusWriter:
    """Writes one process's status file, at most every ``period_s`` (1 Hz by default).

    A loop builds the fields only when the file is due, not on every wake-up::

        if status.due(now):
            status.update(now, **fields())
    """

    def __init__(self, fifo_dir: str | os.PathLike, name: str, *, period_s: float = 1.0) -> None:
        self.dir = status_dir(fifo_dir)
        self.dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.path = self.dir / f"{name}.json"
        self.name = name
        self.period_s = period_s
        self.started_wall = time.time()
        self._last = -1e9
        self._last_error_log = -1e9
        self.errors = 0

    @property
    def next_due(self) -> float:
        """Monotonic time of the next periodic write (for loops computing a select timeout)."""
        return self._last + self.period_s

    def due(self, now: float) -> bool:
        """Whether :meth:`update` at ``now`` (monotonic s) writes the file without ``force``:
        a period has passed since the last write. Cheap: call it on every wake-up."""
        return now - self._last >= self.period_s

    def update(self, now: float, *, force: bool = False, **fields: Any) -> bool:
        """Write the file if it is :meth:`due` (or ``force``).

        ``now`` is monotonic seconds. Returns whether it wrote; a write that fails (directory
        gone, disk full) is counted in ``errors`` and logged at most every 10 s, never raised.
        """
        if not force and not self.due(now):
            return False
        self._last = now
        doc = {
            "name": self.name,
            "pid": os.getpid(),
            "started_wall": self.started_wall,
            "t_mono": now,
            "wall": time.time(),
        } | fields
        try:
            write_atomic(
                self.path, json.dumps(doc, separators=(",", ":"), default=_jsonable), mode=0o644
            )
        except OSError as exc:  # a heartbeat must never stop a control loop
            self.errors += 1
            if now - self._last_error_log >= 10.0:
                self._last_error_log = now
                log.warning(
                    "status file %s: cannot write (%s); %d failure(s) so far",
                    self.path,
                    exc.strerror or exc,
                    self.errors,
                )
            return False
        return True


def write_atomic(path: Path, text: str, *, mode: int = 0o600) -> None:
    """Write ``text`` to ``path`` atomically: a new temporary file beside it, created
    ``O_EXCL | O_NOFOLLOW`` (a symlink or a hard link planted there is never written
    through: a stale one is unlinked first), then renamed over ``path``. Raises OSError."""
    tmp = path.with_name(path.name + ".tmp")
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _jsonable(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def read_status(fifo_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Every status file in the directory, by process name (unreadable files are skipped)."""
    out: dict[str, dict[str, Any]] = {}
    d = status_dir(fifo_dir)
    if not d.is_dir():
        return out
    for p in sorted(d.glob("*.json")):
        try:
            out[p.stem] = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
    return out


def collect(fifo_dir: str | os.PathLike, *, cpu_interval_s: float = 0.2) -> dict[str, Any]:
    """The process table: ``{"processes": {NAME: {pid, state, cpu_percent, rss_mb, uptime_s,
    restarts}}}`` for the names in :data:`PROCESS_NAMES` (state ``absent`` when unknown)."""
    files = read_status(fifo_dir)
    sup = files.get("supervisor", {})
    restarts = sup.get("restarts", {})
    procs: dict[str, Any] = {}
    handles: dict[str, psutil.Process] = {}
    for name in PROCESS_NAMES:
        st = files.get(name)
        row: dict[str, Any] = {
            "pid": None,
            "state": "absent",
            "cpu_percent": None,
            "rss_mb": None,
            "uptime_s": None,
            "restarts": int(restarts.get(name, 0)),
        }
        if st is not None:
            row["pid"] = st.get("pid")
            row["state"] = st.get("state", "unknown")
            try:
                p = psutil.Process(int(st["pid"]))
                p.cpu_percent(None)
                handles[name] = p
            except (psutil.Error, KeyError, TypeError, ValueError):
                row["state"] = "dead"
        procs[name] = row
    if handles:
        time.sleep(cpu_interval_s)
    for name, p in handles.items():
        try:
            with p.oneshot():
                procs[name]["cpu_percent"] = round(p.cpu_percent(None), 1)
                procs[name]["rss_mb"] = round(p.memory_info().rss / 2**20, 1)
                procs[name]["uptime_s"] = round(time.time() - p.create_time(), 1)
        except psutil.Error:
            procs[name]["state"] = "dead"
    return {"processes": procs}
