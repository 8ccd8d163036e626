"""``fusion-svc status``: each process (pid, state, CPU %, RSS, uptime, restarts) and the loop
(fused depth and σ, set-point, command, mode, beam hold and why, each camera's state).

It reads the status files of one pipe directory (``--fifo-dir``). Exit status: 0 while a
process of the set runs there; 1 when none does — never run there (then it says so, and names
the pipe directories of any set that is running, found from the processes' command lines) or
stopped (then it says when). ``--watch`` redraws the view in place every ``--interval`` s
until Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import psutil

from .cliargs import add_common
from .errors import ConfigError
from .status import collect, read_status, status_dir

__all__ = ["add_arguments", "run", "format_table", "format_loop", "running_sets"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p, config=False)
    p.epilog = "the status files' keys, with their units: docs/status.md (in the repository)"
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--watch", action="store_true", help="refresh in place until Ctrl-C")
    p.add_argument(
        "--interval", type=float, default=1.0, metavar="S", help="--watch period (default 1 s)"
    )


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


def _num(v: Any, fmt: str, unit: str) -> str:
    return "-" if not isinstance(v, (int, float)) else f"{v:{fmt}} {unit}"


def format_loop(loop: dict[str, Any] | None) -> str:
    """The loop block under the process table (``loop`` of :func:`~.status.collect`)."""
    if loop is None:
        return "loop: no status from central"
    head = "loop" + (f" (last seen {loop['age_s']:.0f} s ago)" if loop["stale"] else "")
    depth = _num(loop["depth_mm"], ".1f", "mm")
    if loop["sigma_mm"] is not None:
        depth += f" ± {loop['sigma_mm']:.2f} (1σ)"
    act = loop["applied"] or {}
    permit = loop["permit"]
    if permit is not None:  # the permit central sends is what the beam obeys
        why = loop["beam_detail"] or loop["reason"] or loop["beam_reason"] or "?"
        beam = "permitted" if permit else f"HELD: {why}"
    elif loop["beam_hold"] is None:
        beam = "-"
    else:
        beam = "HELD: " + (loop["reason"] or "?") if loop["beam_hold"] else "permitted"
    lines = [
        f"{head}: mode {loop['mode'] or '-'}" + ("   NO CAMERA" if loop["no_camera"] else ""),
        f"  fused depth  {depth}",
        f"  set-point    {_num(loop['ref_mm'], '.1f', 'mm')}"
        f" (tracking {_num(loop['track_mm'], '.1f', 'mm')})",
        f"  command      {_num(loop['command_mA'], '+.1f', 'mA')}; applied: "
        f"{act.get('state') or '-'}, inlet {_num(act.get('inlet_mA'), '.1f', 'mA')}, "
        f"outlet {_num(act.get('outlet_mA'), '.1f', 'mA')}",
        f"  beam         {beam}",
    ]
    if loop["beam_hold"] is False and permit is not False and loop["reason"]:
        lines.append(f"  note         {loop['reason']}")
    for s, cam in loop["cameras"].items():
        use = "fused" if cam["fused"] else ("healthy" if cam["healthy"] else "not used")
        lines.append(
            f"  {s:<11}  {cam['state'] or 'no status'}, {_num(cam['fps'], '.0f', 'fps')}, {use}"
        )
    return "\n".join(lines)


def running_sets() -> list[str]:
    """The ``--fifo-dir`` of each fusion-svc process running here (from their command lines:
    ``--fifo-dir DIR`` or ``--fifo-dir=DIR``, else ``$FUSION_SVC_FIFO_DIR`` of this shell, else
    ./fifo of its working directory), each once."""
    found: list[str] = []
    me = os.getpid()
    for p in psutil.process_iter(["pid", "cmdline", "cwd"]):
        cmd = p.info.get("cmdline") or []
        if p.info["pid"] == me or not any("fusion_svc" in c or "fusion-svc" in c for c in cmd):
            continue
        if not any(c in ("up", "central", "actuator", "tracker", "demo") for c in cmd):
            continue
        d = None
        for i, c in enumerate(cmd):
            if c == "--fifo-dir" and i + 1 < len(cmd):
                d = cmd[i + 1]
            elif c.startswith("--fifo-dir="):
                d = c.split("=", 1)[1]
        d = d or "fifo"
        cwd = p.info.get("cwd")
        path = str(Path(cwd, d)) if cwd and not os.path.isabs(d) else d
        if path not in found:
            found.append(path)
    return found


def _hint(fifo_dir: str, doc: dict) -> str:
    """Why nothing runs in ``fifo_dir``, and where a set may be."""
    if doc["seen"]:
        files = read_status(fifo_dir)
        last = max((float(f.get("wall", 0.0)) for f in files.values()), default=0.0)
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(last)) if last else "?"
        msg = f"no process of the set is running in {fifo_dir} (last status {when})"
    else:
        msg = f"no fusion-svc set has run in {fifo_dir} (no status files in {status_dir(fifo_dir)})"
    here = os.path.realpath(fifo_dir)
    elsewhere = [d for d in running_sets() if os.path.realpath(d) != here]
    if elsewhere:
        msg += "; a set is running with --fifo-dir " + ", ".join(elsewhere)
    env = os.environ.get("FUSION_SVC_FIFO_DIR")
    if env and os.path.realpath(env) != here:
        msg += f"; $FUSION_SVC_FIFO_DIR is {env}"
    return msg + (
        ". Pass the --fifo-dir the set was started with (`fusion-svc up --fifo-dir DIR`), or "
        "start one: `fusion-svc up --sim` in another terminal"
    )


def _show(doc: dict, *, as_json: bool, out: TextIO) -> None:
    if as_json:
        json.dump({"processes": doc["processes"], "loop": doc["loop"]}, out)
        out.write("\n")
    else:
        out.write(format_table(doc) + "\n\n" + format_loop(doc["loop"]) + "\n")


def run(args: argparse.Namespace) -> int:
    if not args.watch:
        doc = collect(args.fifo_dir)
        _show(doc, as_json=args.json, out=sys.stdout)
        if doc["running"] == 0:
            print(f"fusion-svc status: {_hint(args.fifo_dir, doc)}", file=sys.stderr)
            return 1
        return 0
    if not args.interval > 0:
        raise ConfigError(f"--interval: expected > 0 s, found {args.interval!r}")
    tty = sys.stdout.isatty()
    try:
        while True:
            doc = collect(args.fifo_dir)
            if tty:  # home, clear to the end: the view is redrawn in place
                sys.stdout.write("\x1b[H\x1b[J")
            _show(doc, as_json=args.json, out=sys.stdout)
            if doc["running"] == 0:
                sys.stdout.write(f"({_hint(args.fifo_dir, doc)})\n")
            if not tty and not args.json:
                sys.stdout.write("\n")
            sys.stdout.flush()
            time.sleep(args.interval)
    except KeyboardInterrupt:
        return 0
