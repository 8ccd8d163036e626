"""``fusion-svc bench all``: every process benchmark in one run, and their results page.

Runs ``ipc``, ``latency``, ``resources``, ``restart``, ``soak`` and ``load`` one after the other
(``--benches`` to choose; ``tracker`` may be added), each writing ``OUT_DIR/NAME.json``, then
writes ``--markdown`` (default ``docs/results/benchmarks.md``) from those JSON files: one table
per benchmark and the machine each ran on. The page is generated, never edited by hand;
``--from-json`` writes it again from the JSON already there. With the defaults the run takes
about 8 minutes (``--soak-duration``/``--load-duration`` lengthen those two; the 1 h soak is
``--soak-duration 3600``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from . import BENCHES
from .common import positive
from .results import table

__all__ = ["add_arguments", "run", "DEFAULT", "page", "bench_argv"]

DEFAULT = ("ipc", "latency", "resources", "restart", "soak", "load")
#: runs made by hand (too long for ``bench all``), shown on its page when their JSON is there
LONG = ("soak-1h",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out-dir", default="docs/results", help="JSON directory (docs/results)")
    p.add_argument("--markdown", default="docs/results/benchmarks.md", help="the page to write")
    p.add_argument("--benches", default=",".join(DEFAULT), help="comma-separated benchmarks")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--soak-duration", type=positive(float), default=60.0, help="s (60)")
    p.add_argument("--load-duration", type=positive(float), default=150.0, help="s (150)")
    p.add_argument(
        "--from-json", action="store_true", help="only write the page from the JSON there"
    )


def bench_argv(name: str, out: Path, args: argparse.Namespace) -> list[str]:
    """The arguments the suite gives benchmark ``name``."""
    argv = ["--json", str(out)]
    if name in ("latency", "resources", "restart", "soak", "load", "tracker") and args.config:
        argv += ["--config", args.config]
    if name == "latency" and not args.config:  # the fixed grid beside the default
        argv += ["--variants"]
    if name == "soak":
        argv += ["--duration", str(args.soak_duration)]
    if name == "load":
        argv += ["--duration", str(args.load_duration)]
    return argv


def _run_one(name: str, argv: list[str]) -> int:
    mod = importlib.import_module(BENCHES[name][0])
    p = argparse.ArgumentParser(prog=f"fusion-svc bench {name}")
    mod.add_arguments(p)
    return int(mod.run(p.parse_args(argv)) or 0)


def run(args: argparse.Namespace) -> int:
    names = [n for n in args.benches.split(",") if n]
    for n in names:
        if n not in BENCHES or n in ("all", "probe"):
            raise ConfigError(f"--benches: expected names among {DEFAULT} or tracker, found {n!r}")
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    codes: dict[str, int] = {}
    if not args.from_json:
        for n in names:
            t0 = time.monotonic()
            print(f"bench all: {n} ...", file=sys.stderr, flush=True)
            try:
                codes[n] = _run_one(n, bench_argv(n, out_dir / f"{n}.json", args))
            except Exception as exc:  # noqa: BLE001 - one failed bench must not stop the rest
                print(f"bench all: {n} failed: {exc!r}", file=sys.stderr, flush=True)
                codes[n] = 1
            print(
                f"bench all: {n} done in {time.monotonic() - t0:.0f} s (exit {codes[n]})",
                file=sys.stderr,
                flush=True,
            )
    docs = {}
    for n in [*names, *LONG]:  # the long runs made by hand are shown when they are there
        f = out_dir / f"{n}.json"
        if f.is_file():
            docs[n] = json.loads(f.read_text())
    Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
    Path(args.markdown).write_text(page(docs, source=str(out_dir)))
    print(f"bench all: wrote {args.markdown}", file=sys.stderr)
    return max(codes.values(), default=0)


# ------------------------------------------------------------------------------ the page


def _machine_rows(docs: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {n: d.get("machine", {}) for n, d in docs.items()}


def _ipc(d: dict[str, Any]) -> list[str]:
    rows = {
        k: v for k, v in d.items() if k in ("fifo_msgpack", "mp_queue", "unix_dgram", "zmq_ipc")
    }
    rows = {k: (v if isinstance(v, dict) else {"p50_us": "skipped"}) for k, v in rows.items()}
    cols = [
        ("p50_us", "p50 µs"),
        ("p99_us", "p99 µs"),
        ("msgs_per_s", "msgs/s"),
        ("dropped", "dropped in the burst"),
    ]
    return [
        "## ipc: one-way latency and throughput of track frames",
        "",
        f"Frames of {d.get('frame_bytes')} bytes; settings {d.get('settings')}.",
        "",
        table(rows, first="transport", columns=cols),
        "",
    ]


def _ms_row(v: dict[str, Any]) -> dict[str, Any]:
    return {"p50 ms": v.get("p50_ms"), "p99 ms": v.get("p99_ms")}


def _latency_rows(d: dict[str, Any]) -> dict[str, dict[str, Any]]:
    stages = {s: _ms_row(v) for s, v in d.get("stages", {}).items()}
    stages["total: capture (oldest frame) → applied"] = _ms_row(d)
    if d.get("newest"):
        stages["total: capture (newest frame) → applied"] = _ms_row(d["newest"])
    return stages


def _latency(d: dict[str, Any]) -> list[str]:
    lines = [
        "## latency: camera capture → valve current applied",
        "",
        f"{d.get('n')} commands; central's period {d.get('central_ts_s')} s, a due tick waiting "
        f"up to {d.get('central_align_wait_s')} s for a frame (ticks set off by a frame: "
        f"{d.get('ticks_on_frame_fraction')}); tick overruns {d.get('tick_overruns')}; the "
        f"actuator's own figure {d.get('actuator_status')}. The command's `t_capture` is the "
        "oldest camera frame behind it (DESIGN.md); the newest frame's row is how fresh the "
        "command is.",
        "",
        table(_latency_rows(d), first="stage"),
        "",
    ]
    for name, v in d.get("variants", {}).items():
        lines += [
            f"The same, central on its fixed grid (`{name}`: align_wait_s "
            f"{v.get('central_align_wait_s')}), run after it:",
            "",
            table(_latency_rows(v), first="stage"),
            "",
        ]
    return lines + [
        "Tracker capture → track sent, every frame:",
        "",
        table(
            {s: _ms_row(v) | {"n": v.get("n")} for s, v in d.get("tracker", {}).items()},
            first="sensor",
        ),
        "",
        f"Garbage collections after start-up: {d.get('gc')}.",
        "",
    ]


def _resources(d: dict[str, Any]) -> list[str]:
    rows = dict(d.get("processes", {}))
    rows["total (the set)"] = {"cpu_percent": d.get("total_cpu_percent")}
    if d.get("supervisor"):
        rows["supervisor (bench process, not in the total)"] = d["supervisor"]
    cols = [("cpu_percent", "CPU % of one core"), ("rss_mb", "RSS MiB")]
    return [
        "## resources: the set at 30 Hz per camera",
        "",
        f"Tracker rates {d.get('fps')}.",
        "",
        table(rows, first="process", columns=cols),
        "",
    ]


def _restart(d: dict[str, Any]) -> list[str]:
    cols = [
        ("median_s", "median s"),
        ("max_s", "max s"),
        ("runs_s", "runs s"),
        ("import_s", "import s"),
        ("missed", "missed"),
    ]
    return [
        "## restart: kill -9 → first frame of the new process",
        "",
        table(d.get("processes", {}), first="process", columns=cols),
        "",
    ]


def _soak(d: dict[str, Any]) -> list[str]:
    keys = ("duration_s", "rss_growth_mb", "rss_growth_mb_per_h", "fd_growth", "frames_dropped")
    return [
        "## soak",
        "",
        table([{k: d.get(k) for k in keys} | {"restarts": d.get("restarts")}]),
        "",
    ]


def _soak_long(d: dict[str, Any]) -> list[str]:
    return [
        f"## soak, by hand: {d.get('duration_s')} s",
        "",
        "Not part of `bench all` (it takes an hour): `fusion-svc bench soak --duration 3600 "
        "--json docs/results/soak-1h.json`, then `fusion-svc bench all --from-json`.",
        "",
        *_soak(d)[2:],
        table(
            {
                k: {
                    c: v.get(c) for c in ("rss_growth_mb", "fd_growth", "rss_mb_end", "cpu_percent")
                }
                for k, v in d.get("processes", {}).items()
            },
            first="process",
        ),
        "",
    ]


def _load(d: dict[str, Any]) -> list[str]:
    keys = ("tick_overruns", "watchdog_trips", "tick_jitter_p99_ms", "world_read_failures")
    late = d.get("tick_late_ms") or {}
    row = {k: d.get(k) for k in keys} | {
        "tick late after plan p99 ms": late.get("p99"),
        "latency p50/p99 ms": [
            d.get("latency", {}).get("p50_ms"),
            d.get("latency", {}).get("p99_ms"),
        ],
    }
    return [
        f"## load: beside {d.get('hogs')} CPU-bound busy loop(s)",
        "",
        table([row]),
        "",
        "Tracker restart on the loaded machine:",
        "",
        table(d.get("restart", {}), first="process"),
        "",
    ]


def _tracker(d: dict[str, Any]) -> list[str]:
    out = ["## tracker: detector time per frame and detection rate", ""]
    cols = [
        ("ms_median", "median ms"),
        ("ms_p99", "p99 ms"),
        ("ms_max", "max ms"),
        ("detect_rate", "detect rate"),
    ]
    for s, r in d.get("sensors", {}).items():
        modes = {m: v for m, v in r.items() if isinstance(v, dict) and "ms_median" in v}
        out += [f"### {s}", "", table(modes, first="mode", columns=cols), ""]
    return out


_SECTIONS = {
    "ipc": _ipc,
    "latency": _latency,
    "resources": _resources,
    "restart": _restart,
    "soak": _soak,
    "soak-1h": _soak_long,
    "load": _load,
    "tracker": _tracker,
}


def page(docs: dict[str, dict[str, Any]], *, source: str) -> str:
    """The Markdown page of the benchmark documents ``docs`` (name → JSON)."""
    out = [
        "# Benchmarks: latency, footprint, restarts, transport, load",
        "",
        f"Generated by `fusion-svc bench all` from `{source}/*.json`; do not edit by hand "
        "(rerun, or `fusion-svc bench all --from-json`). What each figure means: the "
        "docstrings of `fusion_svc/bench/<name>.py`.",
        "",
        "## The machines",
        "",
        table(_machine_rows(docs), first="bench"),
        "",
    ]
    busy = [  # `load` loads the machine itself: its own load average says nothing
        n
        for n, m in _machine_rows(docs).items()
        if n != "load"
        and isinstance(m.get("load_avg_1m"), (int, float))
        and isinstance(m.get("cores"), int)
        and m["load_avg_1m"] > m["cores"]
    ]
    if busy:
        out += [
            f"**Provisional**: {', '.join(busy)} ran on a busy machine (load average above its "
            "core count); rerun on a quiet one for figures to judge targets by.",
            "",
        ]
    for n, d in docs.items():
        out += _SECTIONS[n](d)
        if d.get("exit_code") not in (None, 0):
            out += [f"*The set exited {d['exit_code']} during this run.*", ""]
    return "\n".join(out).rstrip() + "\n"
