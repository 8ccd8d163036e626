"""``fusion-svc bench tick --recording FILE --json OUT``: what central's tick costs, per tick.

A recording's track frames (:func:`~fusion_svc.bench.recorded.recorded_run`, e.g. a demo's
``run.msgpack``) are fed, in their send order, to central's core as ``fusion-svc central``
builds it from the configuration (:func:`~fusion_svc.central.loop.build_core`), on a simulated
clock: every ``central.ts_s`` the frames sent by then are added and one tick runs. Each
tick's CPU time (``time.thread_time``: the frames' ``add`` and the ``tick`` together, the work
of one control period, no I/O) is recorded. Per fusion method, ``repeats`` passes over the
recording; reported: median, p90, p99 and max over the ticks of all passes, in µs, and the
mean share of one core at the recorded rate.

The module uses only ``build_core``, the configuration and the recording reader, so the same
file runs against an older checkout (``PYTHONPATH=OLD python fusion_svc/bench/tick.py …``)
to compare two versions on one recording side by side.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["tick_costs", "add_arguments", "run"]

log = logging.getLogger(__name__)


def tick_costs(
    path: Path, *, methods: tuple[str, ...], repeats: int = 3, config: str | None = None
) -> dict[str, Any]:
    """Per-tick CPU of central's core on the recording ``path`` (module docstring)."""
    from fusion_svc.bench.recorded import recorded_run
    from fusion_svc.central.loop import build_core
    from fusion_svc.config import load_config

    cfg = load_config(config)
    ts = cfg.central.ts_s
    sc, frames, bad = recorded_run(path)
    out: dict[str, Any] = {
        "recording": str(path),
        "duration_s": round(sc.duration_s, 3),
        "frames": len(frames),
        "bad_records": bad,
        "ts_s": ts,
        "repeats": repeats,
        "methods": {},
    }
    for method in methods:
        costs: list[float] = []
        for _ in range(repeats):
            core = build_core(cfg, fusion=method)
            i, t = 0, 0.0
            while t < sc.duration_s:
                t += ts
                c0 = time.thread_time()
                while i < len(frames) and frames[i].t_send <= t:
                    core.add(frames[i])
                    i += 1
                core.tick(t)
                costs.append(time.thread_time() - c0)
        us = np.array(costs) * 1e6
        out["methods"][method] = {
            "ticks": int(us.size),
            "us_median": round(float(np.median(us)), 1),
            "us_p90": round(float(np.quantile(us, 0.9)), 1),
            "us_p99": round(float(np.quantile(us, 0.99)), 1),
            "us_max": round(float(us.max()), 1),
            "core_share": round(float(us.mean()) * 1e-6 / ts, 5),
        }
        log.info(
            "bench tick: %s median %.1f µs, p99 %.1f µs",
            method,
            out["methods"][method]["us_median"],
            out["methods"][method]["us_p99"],
        )
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--recording",
        type=Path,
        required=True,
        metavar="FILE",
        help="a recording of a run (e.g. a demo's run.msgpack)",
    )
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument(
        "--methods",
        default="adaptive",
        help="comma-separated fusion methods (default: adaptive, central's default)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=3,
        metavar="N",
        help="passes over the recording per method (default 3)",
    )
    p.add_argument(
        "--config", default=None, help="TOML configuration file (default: built-in defaults)"
    )


def run(args: argparse.Namespace) -> int:
    from fusion_svc.errors import ConfigError

    if args.repeats < 1:
        raise ConfigError(f"--repeats: expected >= 1, found {args.repeats}")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    doc = tick_costs(args.recording, methods=methods, repeats=args.repeats, config=args.config)
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    log.info("wrote %s", args.json)
    return 0


if __name__ == "__main__":  # run against another checkout: see the module docstring
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
