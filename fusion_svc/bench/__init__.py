"""``fusion-svc bench NAME --json OUT``: benchmarks that compare side by side in one run.

Each benchmark is a module here with ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib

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
    "interlock": (
        "fusion_svc.bench.interlock",
        "safety chain timings on real processes: e-stop → valves closed, kill → permit lost",
    ),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, (module, helptext) in BENCHES.items():
        q = sub.add_parser(name, help=helptext, description=helptext)
        q.set_defaults(_bench_module=module)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            q.set_defaults(_bench_missing=str(exc))
            continue
        mod.add_arguments(q)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "_bench_missing", None):
        from ..errors import ConfigError

        raise ConfigError(f"bench {args.bench}: not available ({args._bench_missing})")
    return importlib.import_module(args._bench_module).run(args)
