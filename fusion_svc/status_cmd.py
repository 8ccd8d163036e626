"""``fusion-svc status``: pid, state, CPU %, RSS, uptime and restarts of each process."""

from __future__ import annotations

import argparse
import json
import sys

from .cliargs import add_common
from .status import collect

__all__ = ["add_arguments", "run", "format_table"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p, config=False)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def format_table(doc: dict) -> str:
    rows = [("process", "pid", "state", "cpu%", "rss MB", "uptime s", "restarts")]
    for name, r in doc["processes"].items():
        rows.append(
            (
                name,
                *(
                    "-" if r[k] is None else str(r[k])
                    for k in ("pid", "state", "cpu_percent", "rss_mb", "uptime_s", "restarts")
                ),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows
    )


def run(args: argparse.Namespace) -> int:
    doc = collect(args.fifo_dir)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_table(doc))
    return 0
