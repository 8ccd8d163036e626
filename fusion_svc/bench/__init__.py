"""``fusion-svc bench NAME --json OUT``: benchmarks that compare side by side in one run.

Each benchmark is a module here with ``add_arguments(parser)`` and ``run(args) -> int``.
Run as ``fusion-svc bench NAME``, only module ``NAME`` is imported (the other names get their
help line only), so ``bench probe`` wrapping central stays as light as central.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["BENCHES", "add_arguments", "run"]

#: benchmark → (module, one-line help)
BENCHES: dict[str, tuple[str, str]] = {
    "tracker": (
        "fusion_svc.bench.tracker",
        "detection speed and rate: naive vs downsampled vs ROI",
    ),
    "fusion": ("fusion_svc.bench.fusion", "fusion methods: RMSE, NEES on simulated scenarios"),
    "tick": ("fusion_svc.bench.tick", "central's per-tick CPU on a recording"),
    "control": (
        "fusion_svc.bench.control",
        "controllers side by side in the closed loop on simulated plants",
    ),
    "control-design": (
        "fusion_svc.bench.control_design",
        "lqi's weights on the linear closed loop of the plant family (poles, noise, no-noise runs)",
    ),
    "interlock": (
        "fusion_svc.bench.interlock",
        "safety chain timings on real processes: e-stop → valves closed, kill → permit lost",
    ),
    "ipc": ("fusion_svc.bench.ipc", "track-frame transports: FIFO+msgpack vs queue, socket, zmq"),
    "latency": ("fusion_svc.bench.latency", "the sim set at 30 Hz: capture → applied, by stage"),
    "resources": (
        "fusion_svc.bench.resources",
        "CPU (share of one core) and RSS per process of the sim set",
    ),
    "restart": ("fusion_svc.bench.restart", "kill -9 → first new frame, per process"),
    "soak": ("fusion_svc.bench.soak", "the sim set for a long run: RSS, fds, drops over time"),
    "load": ("fusion_svc.bench.load", "the sim set beside a CPU hog on every core"),
    "all": ("fusion_svc.bench.suite", "every benchmark above, and docs/results/benchmarks.md"),
    "probe": ("fusion_svc.bench.probe", "run a command with its pipe reads timed (for latency)"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    wanted = _wanted(sys.argv[1:])
    for name, (module, helptext) in BENCHES.items():
        q = sub.add_parser(name, help=helptext, description=helptext)
        q.set_defaults(_bench_module=module)
        if wanted is not None and name != wanted:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            q.set_defaults(_bench_missing=str(exc))
            continue
        mod.add_arguments(q)


def _wanted(argv: list[str]) -> str | None:
    """The bench named right after ``bench`` on the command line (None: not this process's)."""
    if "bench" not in argv:
        return None
    i = argv.index("bench") + 1
    return argv[i] if i < len(argv) and argv[i] in BENCHES else None


def run(args: argparse.Namespace) -> int:
    if getattr(args, "_bench_missing", None):
        from ..errors import ConfigError

        raise ConfigError(f"bench {args.bench}: not available ({args._bench_missing})")
    return importlib.import_module(args._bench_module).run(args)
