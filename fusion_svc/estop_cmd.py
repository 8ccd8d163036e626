"""``fusion-svc estop``: stop the valves now, until a person clears it.

::

    fusion-svc estop            # hold: both valves closed
    fusion-svc estop --vent     # vent: the outlet opened, the head let down
    fusion-svc estop --clear    # a person ends the e-stop

Setting it writes the flag ``<fifo-dir>/estop`` (:mod:`fusion_svc.estop`: JSON ``mode``,
``by``, ``t_wall``; a new ``O_EXCL | O_NOFOLLOW`` temporary renamed over it), then sends
SIGUSR1 to the actuator (its pid from ``status/actuator.json``, checked to be a running
``fusion-svc actuator`` first) so it acts at once rather than at its next loop iteration. The
actuator holds (or vents) and central holds the beam (reason ``estop``) while the flag exists.
Only ``--clear`` removes it: central and the actuator never do.

Exit status: 0 done (what was done is printed; a flag written with no actuator running still
holds it when it starts); 1 the flag could not be written or removed.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal

import psutil

from .cliargs import add_common
from .errors import EXIT_FAILURE, EXIT_OK
from .estop import clear_flag, flag_path, who, write_flag
from .status import read_status

__all__ = ["add_arguments", "run", "actuator_pid"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--vent", action="store_true", help="vent (open the outlet) instead of holding")
    g.add_argument("--clear", action="store_true", help="end the e-stop (remove the flag)")


def actuator_pid(fifo_dir: str | os.PathLike) -> tuple[int | None, str]:
    """The running actuator's pid from its status file, or None with why not. A pid whose
    process is not a ``fusion-svc actuator`` (exited, reused) is not signalled."""
    st = read_status(fifo_dir).get("actuator")
    if not st or not isinstance(st.get("pid"), int):
        return None, "no actuator status file"
    pid = st["pid"]
    if st.get("state") == "stopped":
        return None, f"the actuator (pid {pid}) has stopped"
    try:
        cmdline = psutil.Process(pid).cmdline()
    except psutil.Error:
        return None, f"the actuator's pid {pid} is not running"
    if "actuator" not in cmdline or not any("fusion" in a for a in cmdline):
        return None, f"pid {pid} is not a fusion-svc actuator ({' '.join(cmdline)[:80]})"
    return pid, ""


def run(args: argparse.Namespace) -> int:
    path = flag_path(args.fifo_dir)
    if args.clear:
        try:
            had = clear_flag(args.fifo_dir)
        except OSError as exc:
            log.error("%s: cannot remove the e-stop flag (%s): the e-stop stays", path, exc)
            return EXIT_FAILURE
        print(f"e-stop cleared ({path} removed)" if had else f"no e-stop was set ({path})")
        return EXIT_OK
    mode = "vent" if args.vent else "hold"
    try:
        flag = write_flag(args.fifo_dir, mode, by=who())
    except OSError as exc:
        log.error("%s: cannot write the e-stop flag (%s): NOT STOPPED", path, exc)
        return EXIT_FAILURE
    pid, why = actuator_pid(args.fifo_dir)
    signalled = ""
    if pid is not None:
        try:
            os.kill(pid, signal.SIGUSR1)
            signalled = f"; SIGUSR1 sent to the actuator (pid {pid})"
        except OSError as exc:
            why = f"SIGUSR1 to pid {pid} failed ({exc.strerror or exc})"
    note = signalled or f"; {why}: the actuator finds the flag when it runs"
    print(f"e-stop set ({flag.mode}) by {flag.by}: {path}{note}")
    return EXIT_OK
