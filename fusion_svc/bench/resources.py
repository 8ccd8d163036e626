"""``fusion-svc bench resources --json OUT``: CPU and memory of the whole set at 30 Hz.

The whole simulated set (actuator, central, both trackers at their cameras' 30 Hz) under the
supervisor for ``--duration`` s; every second each process's CPU time over the last second
(``psutil``'s ``cpu_percent``: % of *one* core) and RSS are sampled. Per process: the mean CPU %
after ``--warmup`` and the largest RSS (MiB); ``total_cpu_percent`` is the sum over the four
processes of the set. ``supervisor`` (this bench process, which also samples) is listed apart
and not in the total. The sim cameras render their frames inside the tracker processes, so a
tracker's figure includes the rendering a real camera's driver would do elsewhere.
"""

from __future__ import annotations

import argparse
from typing import Any

import psutil

from .common import ProcessSampler, SetRun, machine, positive, write_json

__all__ = ["add_arguments", "run", "summarise"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--duration", type=positive(float), default=40.0, help="run, s (40)")
    p.add_argument("--warmup", type=float, default=10.0, help="ignored start, s (10)")


def summarise(samples: dict[str, list[tuple]]) -> dict[str, Any]:
    """``{"processes": {NAME: {"cpu_percent", "rss_mb", "samples"}}, "total_cpu_percent"}``
    from :class:`~.common.ProcessSampler` rows ``(t, cpu %, rss MiB, fds, pid)``."""
    procs = {}
    for name, rows in sorted(samples.items()):
        if not rows:
            continue
        procs[name] = {
            "cpu_percent": round(sum(r[1] for r in rows) / len(rows), 1),
            "rss_mb": round(max(r[2] for r in rows), 1),
            "samples": len(rows),
        }
    total = round(sum(v["cpu_percent"] for v in procs.values()), 1)
    return {"processes": procs, "total_cpu_percent": total}


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    if not 0 <= args.warmup < args.duration:
        raise ConfigError(
            f"--warmup: expected 0 <= warmup < {args.duration} s, found {args.warmup}"
        )
    sampler = ProcessSampler(1.0)
    me = psutil.Process()
    me.cpu_percent(None)
    mine: list[float] = []

    def hook(r: SetRun) -> None:
        if r.sup is not None:
            sampler(r.sup.table())

    print(f"bench resources: the sim set for {args.duration:g} s ...", flush=True)
    r = SetRun(args.duration, config=args.config, hook=hook, tapped=()).run()
    mine.append(me.cpu_percent(None))
    doc = summarise(sampler.after(r.since_ready(args.warmup)))
    doc["supervisor"] = {
        "cpu_percent": round(mine[0], 1),
        "rss_mb": round(me.memory_info().rss / 2**20, 1),
    }
    doc["fps"] = {
        n: s.get("fps") for n, s in sorted(r.statuses.items()) if n.startswith("tracker.")
    }
    doc["restarts"] = {n: row["restarts"] for n, row in r.table.items()}
    doc["settings"] = {"duration_s": args.duration, "warmup_s": args.warmup}
    doc["ready_after_s"] = None if r.t_ready is None else round(r.t_ready - r.t0, 1)
    doc["exit_code"] = r.exit_code
    doc["machine"] = machine()
    write_json(args.json, doc)
    print(
        f"resources: total {doc['total_cpu_percent']} % of one core; "
        + ", ".join(
            f"{n} {v['cpu_percent']} % {v['rss_mb']} MiB" for n, v in doc["processes"].items()
        ),
        flush=True,
    )
    return 0 if r.exit_code == 0 else 1
