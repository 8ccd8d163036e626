"""Samples of the status files for a recording, with each process's CPU and memory use.

:class:`StatusSampler` (used by :class:`fusion_svc.record.Recorder`) returns, at most every
``period_s``, one record body per status file that changed since its last sample::

    {"name": process, "doc": the file's JSON text, "cpu_percent": % of one core since the
     previous sample (None on a process's first), "rss_mb": resident memory, MiB}

The document is kept as text so that a status file with any number of keys fits a record
(the recording's decoder bounds a map's length). :mod:`fusion_svc.report` reads these back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import psutil

from .status import read_status

__all__ = ["StatusSampler"]


class StatusSampler:
    """The status files that changed since the last sample, with the CPU % and RSS of each
    process (psutil), at most every ``period_s``."""

    def __init__(self, fifo_dir: str | Path, *, period_s: float = 1.0) -> None:
        self.fifo_dir = fifo_dir
        self.period_s = period_s
        self._next = 0.0
        self._seen: dict[str, Any] = {}
        self._procs: dict[int, psutil.Process] = {}

    def _usage(self, pid: Any) -> tuple[float | None, float | None]:
        if not isinstance(pid, int) or pid <= 0 or pid == os.getpid():
            return None, None
        try:
            p = self._procs.get(pid)
            if p is None:  # the first cpu_percent of a process is meaningless: start it
                p = self._procs[pid] = psutil.Process(pid)
                p.cpu_percent(None)
                return None, round(p.memory_info().rss / 2**20, 2)
            return round(p.cpu_percent(None), 2), round(p.memory_info().rss / 2**20, 2)
        except psutil.Error:
            self._procs.pop(pid, None)
            return None, None

    def sample(self, now: float, *, force: bool = False) -> list[dict[str, Any]]:
        if not force and now < self._next:
            return []
        self._next = now + self.period_s
        out = []
        for name, doc in read_status(self.fifo_dir).items():
            stamp = (doc.get("pid"), doc.get("t_mono"), doc.get("wall"))
            if self._seen.get(name) == stamp:
                continue
            self._seen[name] = stamp
            alive = doc.get("state") not in ("stopped", "dead", "exited")
            cpu, rss = self._usage(doc.get("pid")) if alive else (None, None)
            out.append(
                {
                    "name": name,
                    "doc": json.dumps(doc, separators=(",", ":")),
                    "cpu_percent": cpu,
                    "rss_mb": rss,
                }
            )
        return out
