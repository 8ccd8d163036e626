"""Shared pieces of the process benchmarks (ipc, latency, resources, restart, soak, load).

- :func:`machine`: what the figures were measured on (CPU, cores, load, Python, kernel);
- :class:`SetRun`: the whole set (actuator, central, both trackers) on the simulated testbed,
  under the real :class:`~fusion_svc.supervisor.Supervisor`, in a temporary pipe directory,
  with a per-turn hook (the supervisor's ``on_tick``, about 10 Hz) and taps held open;
- :class:`ProcessSampler`: CPU % (of one core), RSS and open fds of every child over time;
- :func:`pct`: percentiles that say None for no data.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import psutil

from ..config import load_config
from ..pipes import TapReader, ensure_fifo, tap_path
from ..status import read_status
from ..supervisor import ChildSpec, Supervisor, default_specs, prepare_fifo_dir

__all__ = [
    "machine",
    "positive",
    "write_json",
    "pct",
    "SetRun",
    "ProcessSampler",
    "TAPPED",
]

log = logging.getLogger(__name__)

#: the supervisor's limit for a child's first status file, s (its default is 10 s; a busy shared
#: machine can take longer to import a process, which is not what these benches measure)
START_TIMEOUT_S = 30.0
#: pipes whose taps a :class:`SetRun` holds open (their frames: ``SetRun.taps``)
TAPPED = ("track.xbox360", "track.kinect_v2", "command", "actuator")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what ``platform`` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    """The machine a figure was measured on, and how busy it was (load average at the time)."""
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "memory_gb": round(psutil.virtual_memory().total / 2**30, 1),
        "python": platform.python_version(),
        "kernel": platform.release(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def positive(kind: type) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` > 0, or a clear error naming the value."""

    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a {kind.__name__}, found {text!r}"
            ) from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"expected > 0, found {text!r}")
        return v

    return parse


def write_json(path: str | os.PathLike, doc: dict[str, Any]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")


def pct(values: Iterable[float], q: float, *, scale: float = 1.0, nd: int = 2) -> float | None:
    a = np.asarray(list(values), dtype=float)
    return round(float(np.percentile(a, q)) * scale, nd) if a.size else None


class ProcessSampler:
    """CPU % of one core, RSS (MiB) and open fds of each child, every ``period_s``.

    ``samples[name]`` is a list of ``(t, cpu_percent, rss_mb, fds, pid)``; a restarted child
    continues its name's list with its new pid.
    """

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._next = 0.0
        self._procs: dict[int, psutil.Process] = {}
        self.samples: dict[str, list[tuple[float, float, float, int, int]]] = {}

    def __call__(self, table: dict[str, dict]) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        for name, row in table.items():
            pid = row["pid"]
            if pid is None:
                continue
            try:
                p = self._procs.get(pid)
                if p is None:
                    p = self._procs[pid] = psutil.Process(pid)
                    p.cpu_percent(None)  # the first call only starts the interval
                    continue
                with p.oneshot():
                    row_ = (now, p.cpu_percent(None), p.memory_info().rss / 2**20, p.num_fds())
                self.samples.setdefault(name, []).append((*row_, pid))
            except psutil.Error:
                self._procs.pop(pid, None)

    def after(self, t0: float) -> dict[str, list[tuple[float, float, float, int, int]]]:
        """The samples taken at or after ``t0`` (monotonic s)."""
        return {n: [s for s in v if s[0] >= t0] for n, v in self.samples.items()}


class SetRun:
    """The whole simulated set under the supervisor for ``duration_s``.

    Parameters
    ----------
    duration_s : s, how long the set runs (the supervisor then stops it in order)
    config : TOML path or None
    probe : wrap central and the actuator in ``fusion-svc bench probe`` (their pipe reads are
        time-stamped into ``probe_dir``; see :mod:`.probe`)
    hook : called each supervisor turn with this object (``self.sup`` is the supervisor)
    keep_dir : keep the pipe directory and logs here instead of a temporary one

    After :meth:`run`: ``statuses`` (every status file at the end), ``taps`` (pipe → the JSON
    frames read from its tap, oldest first), ``table`` (the supervisor's view), ``probes``
    (probed process → its :mod:`.probe` document), ``t_ready`` (monotonic s: when every
    process had written its status and central had sent a command; None if never) —
    warm-ups count from there (:meth:`since_ready`), since a busy machine can take many
    seconds to start the set.
    """

    def __init__(
        self,
        duration_s: float,
        *,
        config: str | None = None,
        probe: bool = False,
        hook: Callable[[SetRun], None] | None = None,
        keep_dir: str | None = None,
        tapped: tuple[str, ...] = TAPPED,
    ) -> None:
        self.duration_s = duration_s
        self.config = config
        self.cfg = load_config(config)
        self.probe = probe
        self.hook = hook
        self.keep_dir = keep_dir
        self.tapped = tapped
        self.taps: dict[str, list[dict[str, Any]]] = {p: [] for p in tapped}
        self.statuses: dict[str, dict[str, Any]] = {}
        self.table: dict[str, dict] = {}
        self.t0 = 0.0
        self.exit_code: int | None = None
        self.sup: Supervisor | None = None
        self.fifo = Path()
        self.probe_dir = Path()
        self.log_dir = Path()
        self._readers: dict[str, TapReader] = {}
        self.probes: dict[str, dict[str, Any]] = {}
        self.t_ready: float | None = None
        self._next_ready_check = 0.0

    def _specs(self) -> list[ChildSpec]:
        specs = default_specs(
            str(self.fifo),
            config=self.config,
            sim=True,
            central_args=("--ref-mm", f"{self.cfg.sim.rest_mm:g}"),
        )
        if not self.probe:
            return specs
        out = []
        for s in specs:
            if s.name in ("central", "actuator"):
                wrapped = ("bench", "probe", "--out", str(self.probe_dir / f"{s.name}.json"))
                s = dataclasses.replace(s, argv=wrapped + ("--",) + s.argv)
            out.append(s)
        return out

    def drain_taps(self) -> None:
        for pipe, r in self._readers.items():
            self.taps[pipe] += r.read()

    def _check_ready(self) -> None:
        now = time.monotonic()
        if self.t_ready is not None or now < self._next_ready_check:
            return
        self._next_ready_check = now + 0.5
        st = read_status(self.fifo)
        names = [n for n in self.sup.children] if self.sup is not None else []
        if all(n in st for n in names) and (st.get("central", {}).get("commands_sent") or 0) > 0:
            self.t_ready = now

    def since_ready(self, warmup_s: float) -> float:
        """Monotonic time ``warmup_s`` after the set was ready (its start if it never was)."""
        return (self.t_ready if self.t_ready is not None else self.t0) + warmup_s

    def _tick(self, sup: Supervisor) -> None:
        self.sup = sup
        self._check_ready()
        self.drain_taps()
        if self.hook is not None:
            self.hook(self)

    def run(self) -> SetRun:
        own = self.keep_dir is None
        base = Path(self.keep_dir or tempfile.mkdtemp(prefix="fusion-svc-bench-"))
        self.fifo = base / "fifo"
        self.probe_dir = base / "probe"
        self.log_dir = base / "logs"
        self.probe_dir.mkdir(parents=True, exist_ok=True)
        prepare_fifo_dir(self.fifo, group=self.cfg.pipes.group or None)
        for pipe in self.tapped:
            ensure_fifo(self.fifo / pipe)
            self._readers[pipe] = TapReader(tap_path(self.fifo, pipe))
        sup = Supervisor(
            self._specs(),
            fifo_dir=self.fifo,
            duration_s=self.duration_s,
            log_dir=self.log_dir,
            on_tick=self._tick,
            status_line=False,
            start_timeout_s=START_TIMEOUT_S,
        )
        self.sup = sup
        self.t0 = time.monotonic()
        try:
            self.exit_code = sup.run()
        finally:
            self.drain_taps()
            for r in self._readers.values():
                r.close()
            self.statuses = read_status(self.fifo)
            self.table = sup.table()
            for name in ("central", "actuator") if self.probe else ():
                p = self.probe_dir / f"{name}.json"
                self.probes[name] = json.loads(p.read_text()) if p.is_file() else {}
            if own:
                self._keep_logs_on_failure(base)
        return self

    def _keep_logs_on_failure(self, base: Path) -> None:
        if self.exit_code == 0:
            shutil.rmtree(base, ignore_errors=True)
        else:
            print(f"bench: the set exited {self.exit_code}; logs kept in {base}", file=sys.stderr)
