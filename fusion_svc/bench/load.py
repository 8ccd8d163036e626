"""``fusion-svc bench load --json OUT``: does the control loop keep its period beside a CPU hog?

A CPU-bound job on every core (``--hogs`` processes, default one per core, each a Python busy
loop at the default priority, as another user's job would be), then the whole simulated set at
30 Hz under the supervisor for ``--duration`` s (default 150: two minutes after the warm-up).
Central and the actuator raise their own priority at start-up (:func:`fusion_svc.proc.settle`),
as they do in production. Measured:

- ``tick_overruns`` (central's status) and ``watchdog_trips`` (the actuator's status);
- ``tick_jitter_p99_ms``: p99 over the commands after ``--warmup`` of
  ``|Δt_send − Ts|`` between consecutive commands (taps; a tick with no command shows up too).
  It includes the wait by design for the cameras' frames (``central.align_wait_s``: each
  tick up to that much after its grid time), so it is bounded by about that wait even
  without contention; ``tick_late_ms`` is the part that contention adds;
- ``tick_late_ms``: central's own p50/p99/max of how late each tick ran after its plan (the
  last awaited frame written, or the end of the wait): wake-up and CPU delays only;
- ``latency``: the actuator's capture → applied percentiles (its status);
- ``world_read_failures``: sim world reads that had to fall back to the last good state (the
  trackers' ``source_counters``), and ``world_missing`` (frames with no world state at all);
- ``restart``: both trackers killed once each (``kill -9``) half-way, kill → first new frame
  (:mod:`.restart`), so the restart is also measured on the loaded machine.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
from typing import Any

import numpy as np

from .common import SetRun, machine, pct, positive, write_json
from .restart import Killer, summarise

__all__ = ["add_arguments", "run", "jitter_ms", "hog"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--duration", type=positive(float), default=150.0, help="run, s (150)")
    p.add_argument("--warmup", type=float, default=20.0, help="ignored start, s (20)")
    p.add_argument(
        "--hogs", type=int, default=os.cpu_count() or 1, help="busy loops (default: one a core)"
    )


def hog() -> None:  # pragma: no cover - runs in a child until killed
    """A CPU-bound job: spin for ever."""
    x = 0
    while True:
        x += 1


def jitter_ms(t_send: list[float], ts: float) -> list[float]:
    """``|Δt − Ts|`` between consecutive send times, ms."""
    d = np.diff(np.asarray(t_send, dtype=float))
    return list(np.abs(d - ts) * 1e3)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    if not 0 <= args.warmup < args.duration:
        raise ConfigError(
            f"--warmup: expected 0 <= warmup < {args.duration} s, found {args.warmup}"
        )
    if args.hogs < 0:
        raise ConfigError(f"--hogs: expected >= 0, found {args.hogs}")
    ctx = mp.get_context("fork")
    hogs = [ctx.Process(target=hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    mid = args.warmup + (args.duration - args.warmup) / 2
    killer = Killer(
        ["tracker.xbox360", "tracker.kinect_v2"], warmup=mid, gap=6.0, stop_when_done=False
    )
    print(
        f"bench load: {args.hogs} busy loop(s), the sim set for {args.duration:g} s ...",
        flush=True,
    )
    try:
        r = SetRun(args.duration, config=args.config, hook=killer).run()
    finally:
        for h in hogs:
            h.kill()
            h.join(timeout=5)
    st = r.statuses
    t_from = r.since_ready(args.warmup)
    sends = [
        float(f["t_send"])
        for f in r.taps["command"]
        if isinstance(f.get("t_send"), (int, float)) and f["t_send"] >= t_from
    ]
    jit = jitter_ms(sends, r.cfg.central.ts_s)
    lat = st.get("actuator", {}).get("latency_ms", {})
    trackers = {n: s.get("source_counters", {}) for n, s in st.items() if n.startswith("tracker.")}
    doc: dict[str, Any] = {
        "tick_overruns": st.get("central", {}).get("tick_overruns"),
        "watchdog_trips": st.get("actuator", {}).get("watchdog_trips"),
        "tick_jitter_p99_ms": pct(jit, 99),
        "tick_late_ms": st.get("central", {}).get("tick_late_ms"),
        "align_wait_s": r.cfg.central.align_wait_s,
        "latency": {"p50_ms": lat.get("p50"), "p99_ms": lat.get("p99")},
        "world_read_failures": sum(int(c.get("world_read_failures", 0)) for c in trackers.values()),
        "world_missing": sum(int(c.get("world_missing", 0)) for c in trackers.values()),
        "tick_jitter_p50_ms": pct(jit, 50),
        "commands": len(sends),
        "restart": summarise(killer, r, ["tracker.xbox360", "tracker.kinect_v2"]),
        "restarts": {n: row["restarts"] for n, row in r.table.items()},
        "hogs": args.hogs,
        "settings": {"duration_s": args.duration, "warmup_s": args.warmup},
        "ready_after_s": None if r.t_ready is None else round(r.t_ready - r.t0, 1),
        "exit_code": r.exit_code,
        "machine": machine(),
    }
    write_json(args.json, doc)
    print(
        f"load: overruns {doc['tick_overruns']}, watchdog trips {doc['watchdog_trips']}, "
        f"jitter p99 {doc['tick_jitter_p99_ms']} ms (late after plan {doc['tick_late_ms']}), "
        f"latency {doc['latency']}, "
        f"world read failures {doc['world_read_failures']}, restart {doc['restart']}",
        flush=True,
    )
    return 0 if r.exit_code == 0 else 1
