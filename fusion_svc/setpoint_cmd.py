"""``fusion-svc setpoint``: ask central for a new set-point, through the ``setpoint`` pipe.

::

    fusion-svc setpoint 695        # absolute: 695 mm from the v2 camera
    fusion-svc setpoint --by -5    # relative to central's set-point (negative raises the head)

What can be checked here is (a finite depth, exactly one of the two forms); then one
``setpoint`` frame is written, in one non-blocking ``write()``, to ``<fifo-dir>/setpoint``. No
reader there means central is not running: an error naming the pipe, never a wait. Central
decides whether the set-point is allowed (the bladder's travel, the largest step:
``central/control/reference.py``), logs it and counts it in its status file; this command
waits up to ``--wait`` seconds for that count (the status file is rewritten once a second) and
prints what central said.

Exit status: 0 the frame was written (and accepted, or not confirmed within ``--wait``);
1 no reader or a full pipe, or central refused it (the reason is printed); 78 a bad argument or
an unsafe pipe.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import time
from typing import Any

from .cliargs import add_common
from .config import load_config
from .errors import EXIT_FAILURE, EXIT_OK, ConfigError
from .pipes import FifoWriter, pipe_path
from .status import read_status
from .wire import SetpointFrame

__all__ = ["PIPE", "add_arguments", "run", "frame_from_args"]

log = logging.getLogger(__name__)

#: the pipe central reads set-points from
PIPE = "setpoint"
#: frame ``src``
NAME = "setpoint"
_POLL_S = 0.05


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "mm",
        nargs="?",
        type=float,
        default=None,
        metavar="MM",
        help="absolute set-point, mm (depth from the v2 camera along its optical axis)",
    )
    p.add_argument(
        "--by",
        type=float,
        default=None,
        metavar="±MM",
        help="move the set-point by this much from central's current one, mm "
        "(negative = closer to the camera = the head raised)",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=1.5,
        metavar="S",
        help="wait up to S seconds for central's status file to show the request counted, "
        "and print whether it was accepted (default 1.5; 0: do not wait)",
    )


def frame_from_args(mm: float | None, by: float | None, *, t_send: float) -> SetpointFrame:
    """The frame for ``MM`` or ``--by``; :class:`ConfigError` naming the bad input."""
    if (mm is None) == (by is None):
        raise ConfigError(
            "setpoint: expected either MM (absolute) or --by ±MM (relative), found "
            + ("both" if mm is not None else "neither")
        )
    if mm is not None:
        if not (math.isfinite(mm) and 0 < mm <= 10_000):
            raise ConfigError(f"setpoint: MM expected a depth in (0, 10000] mm, found {mm!r}")
        return SetpointFrame(src=NAME, seq=0, t_send=t_send, ref_mm=float(mm))
    if not (math.isfinite(by) and abs(by) <= 10_000):  # type: ignore[arg-type]
        raise ConfigError(
            f"setpoint: --by expected a finite move of at most 10000 mm, found {by!r}"
        )
    return SetpointFrame(src=NAME, seq=0, t_send=t_send, by_mm=float(by))  # type: ignore[arg-type]


def _counts(st: dict[str, Any]) -> tuple[int, int]:
    return int(st.get("setpoints_accepted", 0)), int(st.get("setpoints_refused", 0))


def _await_verdict(fifo_dir: str, before: tuple[int, int], wait_s: float) -> int:
    """Print central's verdict once its status file counts the request; the exit status."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        time.sleep(_POLL_S)
        st = read_status(fifo_dir).get("central", {})
        accepted, refused = _counts(st)
        if refused > before[1]:
            print(f"refused: {st.get('setpoint_last_refusal', '')}")
            return EXIT_FAILURE
        if accepted > before[0]:
            print(f"accepted: central's set-point is now {st.get('setpoint_last_mm')} mm")
            return EXIT_OK
    print(
        f"written; central's status did not count it within {wait_s:g} s "
        "(its log says whether it was accepted)"
    )
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.wait) and args.wait >= 0):
        raise ConfigError(f"setpoint: --wait expected >= 0 s, found {args.wait!r}")
    frame_from_args(args.mm, args.by, t_send=0.0)  # the input checked before anything else
    group = load_config(args.config).pipes.group or None
    path = pipe_path(args.fifo_dir, PIPE)
    if not os.path.lexists(path):  # do not create it: a mistyped --fifo-dir must not look fine
        log.error(
            "%s: no such pipe: central is not running here (or --fifo-dir is not its pipe "
            "directory)",
            path,
        )
        return EXIT_FAILURE
    before = _counts(read_status(args.fifo_dir).get("central", {}))
    with FifoWriter(path, group=group) as writer:
        frame = frame_from_args(args.mm, args.by, t_send=time.monotonic())  # stamped at send
        if not writer.send(frame):
            if writer.dropped:
                log.error("%s: the pipe is full: central is not reading it; not sent", path)
            else:
                log.error("%s: no reader: central is not running; not sent", path)
            return EXIT_FAILURE
    what = f"{frame.ref_mm:g} mm" if frame.by_mm is None else f"by {frame.by_mm:+g} mm"
    log.info("set-point %s written to %s", what, path)
    if args.wait == 0:
        return EXIT_OK
    return _await_verdict(args.fifo_dir, before, args.wait)
