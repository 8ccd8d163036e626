"""``fusion-svc demo``: the whole set on the simulated testbed, a scripted reference, a report.

Runs ``up --sim`` in real time (this process is the supervisor), records every frame of every
pipe from the taps plus the sim's true state, and scripts the reference through central:
rest (the first third, ~20 s of a 60 s run), a 10 mm raise (head 10 mm closer to the camera),
hold, and return at two thirds. Then writes ``OUT/report.json``, ``OUT/report.png`` and
``OUT/run.msgpack``; each process's log is in ``OUT/logs/``.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

from .cliargs import add_common
from .config import load_config
from .errors import ConfigError
from .record import PIPES, Recorder
from .recording import read_recording
from .report import compute_metrics, plot_report, series_from_records
from .status import read_status
from .supervisor import Supervisor, default_specs, prepare_fifo_dir

__all__ = ["add_arguments", "run", "reference_script"]

log = logging.getLogger(__name__)


def reference_script(duration_s: float, *, raise_mm: float = 10.0) -> str:
    """Central's ``--ref-script``: raise at a third of the run, return at two thirds."""
    return f"{duration_s / 3:.1f}:{-raise_mm:g},{2 * duration_s / 3:.1f}:0"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.set_defaults(fifo_dir=None)
    p.add_argument(
        "--duration",
        type=float,
        default=60.0,
        metavar="S",
        help="length of the run, s (default 60; at least 30)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--raise-mm", type=float, default=10.0, help="size of the scripted raise")


class _ProcessSampler:
    """Samples CPU % and RSS of every child every ``period_s`` (the supervisor's tick hook)."""

    def __init__(self, period_s: float = 2.0) -> None:
        self.period_s = period_s
        self._next = 0.0
        self._procs: dict[int, psutil.Process] = {}
        self.cpu: dict[str, list[float]] = {}
        self.rss: dict[str, float] = {}

    def __call__(self, sup: Supervisor) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        first = self._next == 0.0
        self._next = now + self.period_s
        for name, row in sup.table().items():
            pid = row["pid"]
            if pid is None:
                continue
            try:
                p = self._procs.get(pid)
                if p is None:
                    p = self._procs[pid] = psutil.Process(pid)
                    p.cpu_percent(None)
                    continue
                cpu = p.cpu_percent(None)
                if not first:
                    self.cpu.setdefault(name, []).append(cpu)
                self.rss[name] = max(self.rss.get(name, 0.0), p.memory_info().rss / 2**20)
            except psutil.Error:
                self._procs.pop(pid, None)


def _dropped(statuses: dict[str, dict[str, Any]]) -> dict[str, int | None]:
    out: dict[str, int | None] = {}
    # the writer of each pipe, and its status file's count of frames dropped on it
    writers = {"command": ("central", "commands_dropped"), "beam": ("central", "beam_dropped")}
    writers["actuator"] = ("actuator", "frames_dropped")
    for pipe in PIPES:
        owner, key = writers.get(pipe, ("tracker." + pipe.split(".", 1)[-1], "dropped"))
        st = statuses.get(owner, {})
        v = st.get(key)
        out[pipe] = int(v) if isinstance(v, (int, float)) else None
    return out


def run(args: argparse.Namespace) -> int:
    if not args.duration >= 30:
        raise ConfigError(f"demo: --duration expected >= 30 s, found {args.duration}")
    cfg = load_config(args.config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    own_fifo = args.fifo_dir is None
    fifo = Path(args.fifo_dir or tempfile.mkdtemp(prefix="fusion-svc-demo-"))
    prepare_fifo_dir(fifo, group=cfg.pipes.group or None)
    rec_path = out / "run.msgpack"
    rec_path.unlink(missing_ok=True)
    recorder = Recorder(fifo, rec_path).start()
    specs = default_specs(
        str(fifo),
        config=args.config,
        sim=True,
        central_args=(
            "--ref-mm",
            f"{cfg.sim.rest_mm:g}",
            "--ref-script",
            reference_script(args.duration, raise_mm=args.raise_mm),
        ),
    )
    sampler = _ProcessSampler()
    sup = Supervisor(
        specs, fifo_dir=fifo, duration_s=args.duration, log_dir=out / "logs", on_tick=sampler
    )
    log.info(
        "demo: %.0f s on the simulated testbed; pipes in %s; writing %s", args.duration, fifo, out
    )
    try:
        code = sup.run()
    finally:
        recorder.stop()
    statuses = read_status(fifo)
    records, dec = read_recording(rec_path)
    series = series_from_records(records)
    report: dict[str, Any] = {"duration_s": round(args.duration, 1)}
    report |= compute_metrics(series)
    lat = statuses.get("actuator", {}).get("latency_ms", {})
    report["latency_ms"] = {"p50": lat.get("p50"), "p99": lat.get("p99")}
    report["cpu_percent"] = {n: round(sum(v) / len(v), 1) for n, v in sampler.cpu.items() if v}
    report["rss_mb"] = {n: round(v, 1) for n, v in sampler.rss.items()}
    report["restarts"] = {n: r["restarts"] for n, r in sup.table().items()}
    report["frames_dropped"] = _dropped(statuses)
    report["records"] = recorder.records
    report["exit_code"] = code
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    plot_report(
        series,
        str(out / "report.png"),
        title=f"fusion-svc demo ({args.duration:.0f} s, simulated testbed)",
    )
    if own_fifo:
        shutil.rmtree(fifo, ignore_errors=True)
    print(json.dumps(report, indent=2))
    log.info("demo: wrote %s, %s, %s", out / "report.json", out / "report.png", rec_path)
    return code
