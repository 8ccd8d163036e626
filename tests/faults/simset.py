"""The fault suite's harness: the whole simulated set under `fusion-svc up --sim`, watched
through its taps and status files (never the real pipes), with its children's pids at hand.

Every assertion of the suite is made from what this records (frames from the taps with their
arrival times, the supervisor's status), not from log text.
"""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

from fusion_svc.beam_cmd import PermitWatch
from fusion_svc.pipes import FifoReader, TapReader
from fusion_svc.status import read_status
from fusion_svc.wire import BeamFrame

__all__ = ["SimSet"]


class SimSet:
    """``fusion-svc up --sim`` in ``fifo_dir``; :meth:`pump` collects tap frames.

    frames[pipe] : list of (arrival time.monotonic(), frame dict), oldest first
    watch : with ``beam=True``, the interlock's fail-safe rule (``fusion-svc beam``'s
        :class:`~fusion_svc.beam_cmd.PermitWatch`) over the real ``beam`` pipe: this harness
        is the set's interlock consumer
    """

    def __init__(
        self,
        fifo_dir: Path,
        log_dir: Path,
        *,
        duration_s: float,
        taps: tuple[str, ...],
        config: Path | None = None,
        beam: bool = False,
    ):
        self.fifo_dir = fifo_dir
        self.watch = PermitWatch() if beam else None
        self.beam = FifoReader(fifo_dir / "beam") if beam else None
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fusion_svc",
                "up",
                "--sim",
                "--quiet",
                "--fifo-dir",
                str(fifo_dir),
                "--duration",
                str(duration_s),
                "--log-dir",
                str(log_dir),
                *(["--config", str(config)] if config else []),
            ],
            stdin=subprocess.DEVNULL,
        )
        self.taps: dict[str, TapReader] = {}
        self.frames: dict[str, list[tuple[float, dict[str, Any]]]] = {p: [] for p in taps}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and self.proc.poll() is None:
            for p in taps:
                if p not in self.taps and (fifo_dir / "tap" / p).exists():
                    self.taps[p] = TapReader(fifo_dir / "tap" / p)
            if len(self.taps) == len(taps):
                break
            time.sleep(0.1)
        missing = set(taps) - set(self.taps)
        assert not missing, f"taps never appeared: {sorted(missing)}"

    def pids(self) -> dict[str, int | None]:
        st = read_status(self.fifo_dir).get("supervisor", {}).get("children", {})
        return {n: c.get("pid") for n, c in st.items()}

    def supervisor(self) -> dict[str, Any]:
        return read_status(self.fifo_dir).get("supervisor", {})

    def pump(self, seconds: float, until: Callable[[], bool] = lambda: False) -> bool:
        """Collect tap frames for up to ``seconds``; True as soon as ``until()`` holds."""
        end = time.monotonic() + seconds
        readers: list = list(self.taps.values()) + ([self.beam] if self.beam else [])
        while time.monotonic() < end:
            assert self.proc.poll() is None, f"`up` ended early (rc {self.proc.returncode})"
            select.select(readers, [], [], max(0.0, min(0.02, end - time.monotonic())))
            now = time.monotonic()
            for name, r in self.taps.items():
                self.frames[name].extend((now, f) for f in r.read())
            if self.beam is not None:
                for f in self.beam.read():
                    if isinstance(f, BeamFrame):
                        self.watch.feed(f, now)
            if until():
                return True
        return until()

    def since(self, pipe: str, t: float) -> list[dict[str, Any]]:
        return [f for a, f in self.frames[pipe] if a >= t]

    def permit_lost_after(self, t0: float, limit_s: float) -> float | None:
        """Seconds from ``t0`` until the interlock's rule says hold (the permit frame's own
        expiry when frames stop, or a hold frame's arrival); None if it did not in time.
        Polled every ms."""
        while time.monotonic() - t0 < limit_s:
            self.pump(0.001)
            now = time.monotonic()
            if not self.watch.state(now)[0]:
                if self.watch.deadline == -math.inf:  # a hold frame: lost when it came
                    return now - t0
                return min(now, max(self.watch.deadline, t0)) - t0  # the last permit expired
        return None

    def stop(self) -> int:
        if self.beam is not None:
            self.beam.close()
        for r in self.taps.values():
            r.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def kill_all(self) -> None:
        """Last-resort cleanup: every child the supervisor reported, then the supervisor."""
        for pid in self.pids().values():
            if pid:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
