"""``fusion-svc bench soak --duration S --json OUT``: does the set leak over a long run?

The whole simulated set at 30 Hz under the supervisor for ``--duration`` s (default 60: the
CI-sized run; the 1 h figure is ``--duration 3600``), each process's RSS, open fds and CPU
sampled every ``--every`` s. Growth is measured from the end of ``--warmup`` (caches, the first
full searches and the filters' start-up are done by then) to the end: the median of the first
three samples after the warm-up against the median of the last three, per process, summed for
the set. ``rss_growth_mb_per_h`` extrapolates that to an hour (noisy on a short run).
``frames_dropped``: frames a writer had to drop because its pipe was full (both trackers'
``dropped``, central's ``commands_dropped``); ``restarts``: any process that died meanwhile.
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

from .common import ProcessSampler, SetRun, machine, positive, write_json

__all__ = ["add_arguments", "run", "growth"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--duration", type=positive(float), default=60.0, help="run, s (60)")
    p.add_argument("--warmup", type=float, default=15.0, help="s before growth counts (15)")
    p.add_argument("--every", type=positive(float), default=2.0, help="sample period, s (2)")


def growth(rows: list[tuple]) -> tuple[float, int] | tuple[None, None]:
    """(RSS growth MiB, fd growth) of one process's rows ``(t, cpu, rss, fds, pid)``: median of
    the last three samples minus median of the first three (None, None with fewer than six:
    the run was too short after the warm-up to say)."""
    if len(rows) < 6:
        return None, None
    first, last = rows[:3], rows[-3:]
    rss = statistics.median(r[2] for r in last) - statistics.median(r[2] for r in first)
    fds = statistics.median(r[3] for r in last) - statistics.median(r[3] for r in first)
    return rss, int(fds)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    if not 0 <= args.warmup < args.duration:
        raise ConfigError(
            f"--warmup: expected 0 <= warmup < {args.duration} s, found {args.warmup}"
        )
    sampler = ProcessSampler(args.every)

    def hook(r: SetRun) -> None:
        if r.sup is not None:
            sampler(r.sup.table())

    print(f"bench soak: the sim set for {args.duration:g} s ...", flush=True)
    r = SetRun(args.duration, config=args.config, hook=hook, tapped=()).run()
    after = sampler.after(r.since_ready(args.warmup))
    procs: dict[str, Any] = {}
    for name, rows in sorted(after.items()):
        rss, fds = growth(rows)
        procs[name] = {
            "rss_growth_mb": None if rss is None else round(rss, 2),
            "fd_growth": fds,
            "rss_mb_end": round(rows[-1][2], 1) if rows else None,
            "fds_end": rows[-1][3] if rows else None,
            "cpu_percent": round(sum(x[1] for x in rows) / len(rows), 1) if rows else None,
            "pids": sorted({x[4] for x in rows}),
        }
    span_h = (r.t0 + args.duration - r.since_ready(args.warmup)) / 3600.0
    known = procs and all(v["fd_growth"] is not None for v in procs.values())
    rss_total = sum(v["rss_growth_mb"] for v in procs.values()) if known else None
    st = r.statuses
    dropped = sum(
        int(st.get(n, {}).get(k) or 0)
        for n, k in (
            ("tracker.xbox360", "dropped"),
            ("tracker.kinect_v2", "dropped"),
            ("central", "commands_dropped"),
        )
    )
    doc = {
        "duration_s": args.duration,
        "rss_growth_mb": None if rss_total is None else round(rss_total, 2),
        "rss_growth_mb_per_h": (
            round(rss_total / span_h, 1) if rss_total is not None and span_h > 0 else None
        ),
        "fd_growth": sum(v["fd_growth"] for v in procs.values()) if known else None,
        "frames_dropped": dropped,
        "processes": procs,
        "restarts": {n: row["restarts"] for n, row in r.table.items()},
        "settings": {"warmup_s": args.warmup, "every_s": args.every},
        "ready_after_s": None if r.t_ready is None else round(r.t_ready - r.t0, 1),
        "exit_code": r.exit_code,
        "machine": machine(),
    }
    write_json(args.json, doc)
    print(
        f"soak: {args.duration:g} s, RSS growth {doc['rss_growth_mb']} MiB "
        f"({doc['rss_growth_mb_per_h']} MiB/h), fds {doc['fd_growth']}, "
        f"dropped {dropped}, restarts {sum(doc['restarts'].values())}",
        flush=True,
    )
    if not known:
        print("soak: too few samples after the warm-up to measure growth", flush=True)
    return 0 if r.exit_code == 0 and known else 1
