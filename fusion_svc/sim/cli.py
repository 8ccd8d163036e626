"""``fusion-svc sim``: tools around the simulated testbed.

``fusion-svc sim dump-fakenect DIR --seconds S``
    write a libfreenect ``fakenect`` dump of the simulated Kinect 360 (see
    :mod:`fusion_svc.sim.dump`), then replay it with e.g.
    ``fakenect DIR fusion-svc tracker --sensor xbox360 --source freenect``.
"""

from __future__ import annotations

import argparse
import logging
import sys

from ..config import load_config
from ..errors import ConfigError
from .dump import sim_frame_source, write_fakenect_dump

__all__ = ["add_arguments", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``sim`` sub-commands and their options."""
    from ..cliargs import add_common

    sub = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    d = sub.add_parser(
        "dump-fakenect",
        help="write a fakenect dump directory from the sim "
        "Kinect 360 (INDEX.txt, d-*.pgm, r-*.ppm, a-*.dump, truth.csv)",
        description="Write a fakenect dump of the simulated Kinect 360.",
    )
    d.add_argument("dir", metavar="DIR", help="output directory (created; must hold no dump)")
    d.add_argument("--seconds", type=float, required=True, help="length of the dump, s")
    d.add_argument("--fps", type=float, default=30.0, help="frame rate, Hz (default 30)")
    d.add_argument(
        "--amplitude-mm",
        type=float,
        default=5.0,
        help="head motion: sine amplitude, mm (default 5; 0 = still)",
    )
    d.add_argument(
        "--period-s", type=float, default=6.0, help="head motion: sine period, s (default 6)"
    )
    d.add_argument(
        "--base-mm",
        type=float,
        default=None,
        help="mean head depth, mm (default: sim.rest_mm of the config)",
    )
    d.add_argument(
        "--warm-s",
        type=float,
        default=60.0,
        help="camera on-time at the first frame, s (default 60: past the warm-up "
        "drift; 0 = a cold camera)",
    )
    add_common(d, fifo=False)


def run(args: argparse.Namespace) -> int:
    """Dispatch to the chosen ``sim`` sub-command."""
    if getattr(args, "sim_command", None) != "dump-fakenect":
        raise ConfigError("sim: expected a sub-command (dump-fakenect); see fusion-svc sim -h")
    cfg = load_config(args.config)
    frame_at = sim_frame_source(
        cfg,
        amplitude_mm=args.amplitude_mm,
        period_s=args.period_s,
        warm_s=args.warm_s,
        base_mm=args.base_mm,
    )
    last = [-1]

    def progress(done: int, total: int) -> None:
        pct = 100 * done // total
        if pct // 10 != last[0] // 10 or done == total:
            last[0] = pct
            print(
                f"\rdump-fakenect: {done}/{total} frames ({pct}%)",
                end="",
                file=sys.stderr,
                flush=True,
            )

    info = write_fakenect_dump(
        args.dir, frame_at, seconds=args.seconds, fps=args.fps, progress=progress
    )
    print(file=sys.stderr)
    log.info(
        "wrote %d frames (%.2f s at %.3g Hz, %.1f MB) to %s",
        info.frames,
        info.seconds,
        info.fps,
        info.bytes / 1e6,
        info.path,
    )
    return 0
